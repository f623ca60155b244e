"""JSON numbers written by compiled code, byte for byte as `uuv.runlog.writer.encode_json` (orjson) writes
them: a building block of issue 14's compiled log writing (docs/SPEED.md, "Why the fast-kernel loop's <= 2x
stays out of reach"), where one numba call is to build a step's log messages.

`write_double(buf, at, x)` and `write_int(buf, at, v)` write a float64 / int64 into the uint8 array
`buf` from index `at` and return the index after it; `write_array(buf, at, values)` writes a float64
array as orjson writes a list of floats. The caller guarantees room: MAX_DOUBLE (24) bytes a double,
MAX_INT (20) an integer; less raises IndexError (numba checks no bounds). The digits are Ryu's (Adams,
"Ryu: fast float-to-string conversion", PLDI 2018): the shortest decimal that parses back to the same
double, the nearest to it when several are that short (ties to an even last digit), from one
64x128-bit product per bound, no big integers and no float formatting. Its multipliers (the top 125
bits of 5^i, or of 2^k / 5^q rounded up) and shifts are computed here at import with Python's exact
integers, one row per binary exponent.
orjson's layout, measured on every decimal exponent and digit count (orjson 3.13.0): a number whose
scientific exponent E (x = d.ddd * 10^E) is in -5 <= E < 16 is written fixed (`0.00001`,
`1000000000000000.0`, `123.456`, with `.0` when it has no fraction), any other in exponent notation
with the exponent's sign and no padding (`1e-7`, `2.5e+16`, `5e-324`); `-0.0`; NaN and +-inf `null`.

Verified against `orjson.dumps` on millions of doubles (tests/test_json_numbers.py: random bit
patterns, float32 values, short decimals, powers of 2 and 10 and their neighbours, the notation's
thresholds, subnormals, the extremes).

Cost per number, `python -m uuv.runlog.json_numbers` (200,000 numbers, the best of 5 rounds, `write_array`
called from Python beside `orjson.dumps(list_of_floats)` of the same numbers, in one run; two runs on 2
shared cores at a load average of 1.7): random bit patterns 97.6-102.3 ns against orjson's 36.6-37.5 ns
(2.67-2.73x), float32 values of a state 89.1-89.7 against 35.2-36.1 ns (2.47-2.55x). Ryu's digits take
~52 ns of it (a throwaway loop timing `_shortest` alone): orjson 3.13's float writer is faster than Ryu.
Cold compile of the three public functions 7.6-10.7 s (write_double 6.2 s of it with numba's first
compile; `tests/background.py` warms it for the suite), loaded from the cache in ~1 s with numba's import.

Compiled with numba (`uuv.mavlink.jit.load_numba`: the project's cache) when a public name is first
looked up: importing this module does not import numba. Another compiled module imports the names
(`from uuv.runlog.json_numbers import write_double`) and, numba's cache not following a call into
another file, closes over `uuv.mavlink.jit.stamp(Path(json_numbers.__file__))`.
"""

import numpy as np

from uuv.mavlink import jit

MAX_DOUBLE = 24  # `-2.2250738585072014e-308`
MAX_INT = 20  # `-9223372036854775808`
PUBLIC = ("write_double", "write_int", "write_array")

MANTISSA_BITS, EXPONENT_BIAS = 52, 1023
MULTIPLIER_BITS = 125  # Ryu's POW5_BITCOUNT and POW5_INV_BITCOUNT for doubles


def _ryu_rows() -> tuple[np.ndarray, ...]:
    """Per biased exponent (0-2046): the multiplier's low and high 64 bits, the shift of the 64x128-bit
    product (less 64), q and the decimal exponent e10 of Ryu's bounds (vr, vp, vm) = floor(4m*2^e2 *
    10^-e10) (Adams 2018, section 3)."""
    low, high, shift, qs, e10s = [], [], [], [], []
    for biased in range(2047):
        e2 = max(biased, 1) - EXPONENT_BIAS - MANTISSA_BITS - 2
        if e2 >= 0:
            q = len(str(2 ** e2)) - 1 - (e2 > 3)  # floor(e2 * log10(2)), less one past 2^3
            bits = (5 ** q).bit_length()
            multiplier = 2 ** (bits - 1 + MULTIPLIER_BITS) // 5 ** q + 1  # 2^k / 5^q, rounded up
            j, e10 = -e2 + q + bits - 1 + MULTIPLIER_BITS, q
        else:
            q = len(str(5 ** -e2)) - 1 - (-e2 > 1)  # floor(-e2 * log10(5)), less one past 5^1
            i = -e2 - q
            multiplier = 5 ** i >> max((5 ** i).bit_length() - MULTIPLIER_BITS, 0) << max(
                MULTIPLIER_BITS - (5 ** i).bit_length(), 0)  # the top 125 bits of 5^i
            j, e10 = q - ((5 ** i).bit_length() - MULTIPLIER_BITS), q + e2
        assert 64 < j < 128 and multiplier < 2 ** 128, (biased, j)  # `_shifted_product`'s range
        low.append(multiplier & (2 ** 64 - 1))
        high.append(multiplier >> 64)
        shift.append(j - 64)
        qs.append(q)
        e10s.append(e10)
    return (np.array(low, np.uint64), np.array(high, np.uint64), np.array(shift, np.uint64),
            np.array(qs, np.int64), np.array(e10s, np.int64))


MUL_LOW, MUL_HIGH, SHIFT, Q, E10 = _ryu_rows()
POW10 = np.array([10 ** k for k in range(20)], np.uint64)
LOW32, U0, U1, U2, U4, U5, U10, U100, U32, U64 = (np.uint64(v) for v in (2 ** 32 - 1, 0, 1, 2, 4, 5, 10, 100, 32, 64))
U1E4, U1E8 = np.uint64(10 ** 4), np.uint64(10 ** 8)
DIGIT_PAIRS = np.frombuffer(b"".join(b"%02d" % i for i in range(100)), np.uint8)
SIGN_BIT, EXPONENT_MASK, MANTISSA_MASK = np.uint64(1 << 63), np.uint64(2047), np.uint64(2 ** 52 - 1)
HIDDEN_BIT, U52 = np.uint64(1 << 52), np.uint64(52)
NULL = np.frombuffer(b"null", np.uint8)
ZERO, DOT, MINUS, PLUS, E = (ord(c) for c in "0.-+e")
COMMA, OPEN, CLOSE = ord(","), ord("["), ord("]")

_PLAIN = {}  # name -> (plain function, inline), replaced by its numba dispatcher on first use of a public name


def _nopython(func=None, *, inline=True):
    """Marks a function for numba, by default inlined into its compiled callers: a call that passes an
    array costs ~13 ns (a throwaway loop writing 17 digits: 25.8 ns a call, 10.5 ns inlined). The public
    ones are called, not inlined: each inlined copy adds to its caller's cold compile (a caller with ten
    inlined `write_double`s took 46 s)."""
    if func is None:
        return lambda func: _nopython(func, inline=inline)
    _PLAIN[func.__name__] = func, "always" if inline else "never"
    return func


def __getattr__(name):
    """A public name compiles the module (numba imported here, not at the module's import)."""
    if name in PUBLIC:
        _compile()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _compile() -> None:
    """Each marked function becomes its dispatcher, under its own name (so that compiled callers find
    dispatchers) and, for a public one, its name without the underscore."""
    namespace = globals()
    if PUBLIC[0] in namespace:
        return
    numba = jit.load_numba()
    namespace["_bits"] = numba.extending.intrinsic(_bits_of_double)
    for name, (func, inline) in _PLAIN.items():
        namespace[name] = numba.njit(cache=True, nogil=True, inline=inline)(func)
        if name[1:] in PUBLIC:
            namespace[name[1:]] = namespace[name]


def _bits_of_double(typingctx, x):
    """The IEEE-754 bits of a float64, as uint64 (numba has no scalar `view`)."""
    from llvmlite import ir
    from numba.core import types

    if x != types.float64:
        return None
    return types.uint64(types.float64), lambda context, builder, signature, args: builder.bitcast(
        args[0], ir.IntType(64))


@_nopython
def _product(a, b):
    """(low, high) 64-bit halves of the 128-bit a * b, from four 32x32-bit products."""
    a_low, a_high, b_low, b_high = a & LOW32, a >> U32, b & LOW32, b >> U32
    low_low = a_low * b_low
    middle = a_high * b_low + (low_low >> U32)  # < 2^64: (2^32-1)^2 + 2^32-1
    middle2 = a_low * b_high + (middle & LOW32)
    return (middle2 << U32) | (low_low & LOW32), a_high * b_high + (middle >> U32) + (middle2 >> U32)


@_nopython
def _shifted_product(m, low, high, shift):
    """floor(m * (high * 2^64 + low) / 2^(64 + shift)) for m < 2^55, 0 < shift < 64 (Ryu's mulShift64)."""
    _, carry_in = _product(m, low)
    sum_low, sum_high = _product(m, high)
    sum_low += carry_in
    sum_high += U1 if sum_low < carry_in else U0
    return (sum_high << (U64 - shift)) | (sum_low >> shift)


@_nopython(inline=False)
def _fives(value):
    """How many times 5 divides `value` (> 0)."""
    count = 0
    while value % U5 == U0:
        value //= U5
        count += 1
    return count


@_nopython(inline=False)  # scalars only: a call costs little, and its callers compile fast
def _shortest(mantissa, biased):
    """(digits, e10): the shortest decimal digits * 10^e10 that reads back as the finite positive double
    with these fields, the nearest when several are that short (Ryu's d2d)."""
    if biased == 0:
        m2 = mantissa
    else:
        m2 = mantissa | HIDDEN_BIT
    accept_bounds = (m2 & U1) == U0  # round-half-even reading takes an even mantissa's halfway points
    mv = U4 * m2
    mm_shift = U1 if mantissa != U0 or biased <= 1 else U0  # the gap below is half as wide at 2^k
    low, high, shift, q = MUL_LOW[biased], MUL_HIGH[biased], SHIFT[biased], Q[biased]
    vr = _shifted_product(mv, low, high, shift)
    vp = _shifted_product(mv + U2, low, high, shift)
    vm = _shifted_product(mv - U1 - mm_shift, low, high, shift)
    vm_zeros = vr_zeros = False  # whether vm / vr dropped only zeros (the product was exact)
    e2 = max(biased, 1) - EXPONENT_BIAS - MANTISSA_BITS - 2
    if e2 >= 0:  # vr = floor(mv * 2^e2 / 10^q): exact when 5^q divides mv (never past q = 21, Ryu's bound)
        if q <= 21:
            if mv % U5 == U0:
                vr_zeros = _fives(mv) >= q
            elif accept_bounds:
                vm_zeros = _fives(mv - U1 - mm_shift) >= q
            elif _fives(mv + U2) >= q:
                vp -= U1
    elif q <= 1:
        vr_zeros = True
        if accept_bounds:
            vm_zeros = mm_shift == U1
        else:
            vp -= U1
    elif q < 63:  # vr = floor(mv * 5^i / 2^q): exact when 2^q divides mv
        vr_zeros = (mv & ((U1 << np.uint64(q)) - U1)) == U0
    removed, last = 0, U0
    if vm_zeros or vr_zeros:
        while vp // U10 > vm // U10:
            vm_zeros &= vm % U10 == U0
            vr_zeros &= last == U0
            last = vr % U10
            vr, vp, vm = vr // U10, vp // U10, vm // U10
            removed += 1
        if vm_zeros:
            while vm % U10 == U0:
                vr_zeros &= last == U0
                last = vr % U10
                vr, vp, vm = vr // U10, vp // U10, vm // U10
                removed += 1
        if vr_zeros and last == U5 and vr % U2 == U0:
            last = U4  # exactly halfway: round to even
        up = (vr == vm and (not accept_bounds or not vm_zeros)) or last >= U5
    else:
        while vp // U10 > vm // U10:
            last = vr % U10
            vr, vp, vm = vr // U10, vp // U10, vm // U10
            removed += 1
        up = vr == vm or last >= U5
    return vr + (U1 if up else U0), E10[biased] + removed


@_nopython
def _length(value):
    """The number of decimal digits of `value` (1 for 0), counted down: most logged numbers have 15-17."""
    n = 20
    while n > 1 and value < POW10[n - 1]:
        n -= 1
    return n


@_nopython
def _write_pair(buf, at, pair):
    """The two digits of `pair` (< 100) at buf[at], buf[at + 1]."""
    buf[at], buf[at + 1] = DIGIT_PAIRS[U2 * pair], DIGIT_PAIRS[U2 * pair + U1]


@_nopython
def _write_digits(buf, at, value, n):
    """The last `n` decimal digits of `value`, leading zeros kept; the index after them. Eight digits at a
    time from their own remainder, two by two, so that the divisions do not wait on each other."""
    end = at + n
    while n > 8:
        eight = value % U1E8
        value //= U1E8
        n -= 8
        high, low = eight // U1E4, eight % U1E4
        _write_pair(buf, at + n, high // U100)
        _write_pair(buf, at + n + 2, high % U100)
        _write_pair(buf, at + n + 4, low // U100)
        _write_pair(buf, at + n + 6, low % U100)
    while n >= 2:
        n -= 2
        _write_pair(buf, at + n, value % U100)
        value //= U100
    if n:
        buf[at] = ZERO + np.uint8(value % U10)
    return end


@_nopython
def _point_after(buf, at, k):
    """buf[at + 1:at + k + 1] moved to buf[at:at + k], and the decimal point at at + k."""
    for i in range(at, at + k):
        buf[i] = buf[i + 1]
    buf[at + k] = DOT


@_nopython(inline=False)  # one copy, called by `write_array` and by other modules' compiled code
def _write_double(buf, at, x):
    """orjson's bytes of the float64 `x` into `buf` from `at`; the index after them."""
    if at < 0 or buf.size - at < MAX_DOUBLE:
        raise IndexError("json_numbers.write_double: buf has no MAX_DOUBLE (24) bytes left at `at`")
    bits = _bits(float(x))
    biased, mantissa = np.int64((bits >> U52) & EXPONENT_MASK), bits & MANTISSA_MASK
    if biased == 2047:
        buf[at:at + 4] = NULL
        return at + 4
    if bits & SIGN_BIT:
        buf[at] = MINUS
        at += 1
    if biased == 0 and mantissa == U0:
        buf[at], buf[at + 1], buf[at + 2] = ZERO, DOT, ZERO
        return at + 3
    digits, e10 = _shortest(mantissa, biased)
    n = _length(digits)
    exponent = e10 + n - 1  # the scientific one: x = d.ddd * 10^exponent
    fixed, whole = -5 <= exponent < 16, n <= exponent + 1
    if fixed and exponent < 0:  # 0.000ddd
        for i in range(-exponent + 1):
            buf[at + i] = ZERO
        buf[at + 1] = DOT
        start = at + 1 - exponent
    else:  # the digits from at + 1 where a point goes in after the first one(s), else from at
        start = at if (whole if fixed else n == 1) else at + 1
    end = _write_digits(buf, start, digits, n)  # one call site: each is a copy (inlined)
    if fixed and exponent >= 0:
        if not whole:  # ddd.ddd
            _point_after(buf, at, exponent + 1)
            return end
        for i in range(exponent + 1 - n):  # ddd000.0
            buf[end + i] = ZERO
        end += exponent + 1 - n
        buf[end], buf[end + 1] = DOT, ZERO
        return end + 2
    if fixed:
        return end
    if n > 1:  # d.ddde+XX, else de+XX
        _point_after(buf, at, 1)
    buf[end], buf[end + 1] = E, PLUS if exponent > 0 else MINUS
    end += 2
    magnitude = abs(exponent)  # 1-324
    if magnitude >= 100:
        buf[end] = ZERO + magnitude // 100
        end += 1
    if magnitude >= 10:
        buf[end] = ZERO + magnitude // 10 % 10
        end += 1
    buf[end] = ZERO + magnitude % 10
    return end + 1


@_nopython(inline=False)
def _write_int(buf, at, v):
    """orjson's bytes of the int64 `v` into `buf` from `at`; the index after them."""
    if at < 0 or buf.size - at < MAX_INT:
        raise IndexError("json_numbers.write_int: buf has no MAX_INT (20) bytes left at `at`")
    v = np.int64(v)
    if v < 0:
        buf[at] = MINUS
        magnitude = np.uint64(-(v + 1)) + U1  # -2^63 has no int64 negation
        at += 1
    else:
        magnitude = np.uint64(v)
    return _write_digits(buf, at, magnitude, _length(magnitude))


@_nopython(inline=False)
def _write_array(buf, at, values):
    """orjson's bytes of `list(values)` (float64) into `buf` from `at`, no spaces; the index after them.
    Room: 2 + (MAX_DOUBLE + 1) * len(values) bytes."""
    if at < 0 or buf.size - at < 2 + (MAX_DOUBLE + 1) * values.size:
        raise IndexError("json_numbers.write_array: buf has no 2 + 25 * len(values) bytes left at `at`")
    buf[at] = OPEN
    at += 1
    for i in range(values.size):
        if i:
            buf[at] = COMMA
            at += 1
        at = _write_double(buf, at, values[i])  # called: inlined, this compiled in 12.7 s instead of 0.8
    buf[at] = CLOSE
    return at + 1


def bench(count: int = 200_000, rounds: int = 5) -> None:
    """Prints the cost per number of `write_array` and of `orjson.dumps(list)`, side by side, on random
    doubles and on float32 values in a vehicle's ranges (the wire's); bytes checked equal first."""
    import time

    import orjson

    _compile()
    write = _write_array
    rng = np.random.default_rng(14)
    sets = {"random doubles": rng.integers(0, 2 ** 64, count, np.uint64, endpoint=False).view(np.float64),
            "float32 state": rng.uniform(-50, 50, count).astype(np.float32).astype(np.float64)}
    buf = np.empty(2 + (MAX_DOUBLE + 1) * count, np.uint8)
    for name, values in sets.items():
        listed = values.tolist()
        assert bytes(buf[:write(buf, 0, values)]) == orjson.dumps(listed), name
        best = {"orjson.dumps(list)": float("inf"), "write_array": float("inf")}
        for _ in range(rounds):
            for what, call in (("orjson.dumps(list)", lambda: orjson.dumps(listed)),
                               ("write_array", lambda: write(buf, 0, values))):
                start = time.perf_counter()
                call()
                best[what] = min(best[what], time.perf_counter() - start)
        costs = {what: seconds / count * 1e9 for what, seconds in best.items()}
        print(f"{name}: " + ", ".join(f"{what} {ns:.1f} ns" for what, ns in costs.items())
              + f" a number; write_array / orjson {costs['write_array'] / costs['orjson.dumps(list)']:.2f}")


if __name__ == "__main__":
    import sys

    bench(*map(int, sys.argv[1:]))
