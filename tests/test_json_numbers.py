"""The compiled JSON number writer (`uuv.runlog.json_numbers`) writes the bytes `encode_json` (orjson)
writes, for every kind of double: the log writing that issue 14 compiles must not change a byte of
the logs. Each set goes through one compiled call into one buffer and is compared with orjson's
bytes of the same list."""

import subprocess
import sys

import numpy as np
import orjson
import pytest

numba = pytest.importorskip("numba")

from uuv.runlog import json_numbers  # noqa: E402

RNG_SEED = 14


def assert_as_orjson(values: np.ndarray) -> None:
    """`write_array`'s bytes of `values` are orjson's of the same list; else the first number that
    differs, with its bits."""
    values = np.ascontiguousarray(values, np.float64)
    buf = np.empty(2 + (json_numbers.MAX_DOUBLE + 1) * values.size, np.uint8)
    ours = bytes(buf[:json_numbers.write_array(buf, 0, values)])
    theirs = orjson.dumps(values.tolist())
    if ours != theirs:
        for i, (a, b) in enumerate(zip(ours[1:-1].split(b","), theirs[1:-1].split(b","), strict=True)):
            assert a == b, f"{values[i]!r} (bits {values[i:i + 1].view(np.uint64)[0]:#018x}): {a} != orjson's {b}"
        assert ours == theirs


def neighbours(values: np.ndarray) -> np.ndarray:
    """`values`, the doubles just below and above each, and their negatives."""
    with np.errstate(over="ignore"):  # max's neighbour above is inf
        around = np.concatenate([values, np.nextafter(values, -np.inf), np.nextafter(values, np.inf)])
    return np.concatenate([around, -around])


@pytest.mark.slow
def test_random_bit_patterns():
    """A million doubles uniform over the 64-bit patterns: every exponent, NaNs and infinities among them."""
    bits = np.random.default_rng(RNG_SEED).integers(0, 2 ** 64, 1_000_000, np.uint64, endpoint=False)
    assert_as_orjson(bits.view(np.float64))


def test_float32_values_widened_as_the_wire_carries_them():
    """What the logs hold most: MAVLink's float32 fields read back as doubles (random patterns, and the
    vehicle's positions, angles, quaternions, speeds, rates, forces and times)."""
    rng = np.random.default_rng(RNG_SEED)
    patterns = rng.integers(0, 2 ** 32, 200_000, np.uint32, endpoint=False).view(np.float32)
    ranges = np.concatenate([rng.uniform(-200, 200, 30_000), rng.uniform(-np.pi, np.pi, 30_000),
                             rng.uniform(-1, 1, 30_000), rng.normal(0, 2, 30_000), rng.normal(0, 1e-3, 30_000),
                             rng.uniform(-300, 300, 30_000), np.arange(0, 300, 0.01)])
    with np.errstate(invalid="ignore"):  # signalling NaN patterns (null either way)
        assert_as_orjson(np.concatenate([patterns, ranges.astype(np.float32)]).astype(np.float64))


def test_short_decimals_read_from_text():
    """Doubles parsed from few digits (0.1, 2.5e-05, 123.456, ...): where the shortest digits are exact
    ties and trailing zeros (Ryu's vr/vm trailing-zero paths), and where several candidates are short."""
    rng = np.random.default_rng(RNG_SEED)
    digits = rng.integers(1, 10 ** rng.integers(1, 18, 200_000), dtype=np.int64)
    exponents = rng.integers(-340, 310, 200_000)
    values = np.array([float(f"{d}e{e}") for d, e in zip(digits.tolist(), exponents.tolist(), strict=True)])
    integers = np.arange(0, 100_000, dtype=np.float64)
    assert_as_orjson(np.concatenate([values, integers, integers / 100, integers / 1000, integers * 1e10]))


def test_powers_thresholds_and_extremes():
    """Every power of two and of ten a double holds, the integers around 2^53, the notation's switches
    on both sides (1e-5, 1e16 and every decimal exponent with 1-17 digits), subnormals, the extremes,
    +-0, NaN and +-inf, with their neighbours and negatives."""
    twos = np.ldexp(1.0, np.arange(-1074, 1024))
    tens = np.array([float(f"1e{k}") for k in range(-323, 309)])
    pattern = [float(f"{'123456789' * 2}"[:n] + f"e{e - n + 1}") for e in range(-324, 309) for n in range(1, 18)]
    nines = [float("9" * n + f"e{e - n + 1}") for e in range(-324, 309) for n in range(1, 18)]
    near_2_53 = 2.0 ** 53 + np.arange(-1000, 1000)
    thresholds = np.array([1e-5, 9.999999999999999e-6, 1e16, 9999999999999998.0, 1e15, 1e-4, 1e-6, 1e-7])
    subnormals = np.concatenate([np.arange(1, 2000, dtype=np.uint64), 2 ** 52 - np.arange(1, 2000, dtype=np.uint64),
                                 np.uint64(1) << np.arange(52, dtype=np.uint64)]).view(np.float64)
    info = np.finfo(np.float64)
    extremes = np.array([info.max, info.tiny, info.smallest_subnormal, info.eps, 0.0, np.nan, np.inf, 1.0])
    values = neighbours(np.concatenate([twos, tens, pattern, nines, near_2_53, thresholds, subnormals, extremes]))
    assert_as_orjson(values)
    longest = max(len(orjson.dumps(v)) for v in values.tolist())
    assert longest == json_numbers.MAX_DOUBLE  # the room a caller leaves a number is enough, and not more


@numba.njit
def _mixed(buf, ints, doubles):
    """[int, double, int, double, ...] written by a compiled caller, as a log message's writer will."""
    at = 0
    buf[at] = ord("[")
    at += 1
    for i in range(ints.size):
        if i:
            buf[at] = ord(",")
            at += 1
        at = json_numbers.write_int(buf, at, ints[i])
        buf[at] = ord(",")
        at = json_numbers.write_double(buf, at + 1, doubles[i])
    buf[at] = ord("]")
    return at + 1


@pytest.mark.slow
def test_integers_and_doubles_from_another_compiled_function():
    """`write_int` on 0, +-1, the int64 extremes, powers of ten and their neighbours and random integers of
    every length, beside doubles, called from another njit function."""
    rng = np.random.default_rng(RNG_SEED)
    info = np.iinfo(np.int64)
    tens = np.array([10 ** k for k in range(19)], np.int64)
    ints = np.concatenate([[0, 1, -1, info.max, info.min, info.min + 1, info.max - 1], tens, tens - 1, tens + 1,
                           -tens, 1 - tens, rng.integers(info.min, info.max, 50_000, endpoint=True),
                           rng.integers(-2 ** 20, 2 ** 20, 50_000)]).astype(np.int64)
    doubles = rng.normal(0, 100, ints.size)
    buf = np.empty(ints.size * (json_numbers.MAX_INT + json_numbers.MAX_DOUBLE + 2) + 2, np.uint8)
    ours = bytes(buf[:_mixed(buf, ints, doubles)])
    mixed = [x for pair in zip(ints.tolist(), doubles.tolist(), strict=True) for x in pair]
    assert ours == orjson.dumps(mixed)


def test_a_buffer_without_room_is_refused_not_overrun():
    """numba checks no bounds: a write that could pass the buffer's end raises instead."""
    buf = np.zeros(json_numbers.MAX_DOUBLE + 4, np.uint8)
    with pytest.raises(IndexError, match="write_double"):
        json_numbers.write_double(buf, 5, 1.0)
    with pytest.raises(IndexError, match="write_int"):
        json_numbers.write_int(buf, buf.size - json_numbers.MAX_INT + 1, 7)
    with pytest.raises(IndexError, match="write_array"):
        json_numbers.write_array(buf, 0, np.ones(2))
    assert not buf.any()


@pytest.mark.slow
def test_importing_the_module_does_not_import_numba():
    """numba stays optional (the `fast` extra): only the first use of a compiled name imports it."""
    code = ("import sys\nfrom uuv.runlog import json_numbers\nassert 'numba' not in sys.modules\n"
            "json_numbers.write_int\nassert 'numba' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
