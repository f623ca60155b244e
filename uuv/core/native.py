"""A C function called by address from numba-compiled code (`c_call`): how the bridge's compiled answer
and the controller's batched runner call the FMU's fmi2SetReal / fmi2DoStep / fmi2GetReal
(`bridge.plant.Plant.c_step` gives the addresses).

Why by address: an address is a plain number, so a cached compiled function does not depend on where
a process loaded the FMU, and a call is one machine call, with no ctypes object in between. Import
this module once numba is loaded with the project's cache (`uuv.mavlink.jit.load_numba`). A cached
caller keeps `c_call`'s code in its own cache entry, so this file is among the files it follows
(`uuv.mavlink.jit.stamp` in a factory's closure, or `uuv.mavlink.jit.forget_stale` for a module).
"""

from llvmlite import ir  # numba's, there once numba is
from numba import extending
from numba.core import types


@extending.intrinsic
def c_call(typingctx, address, a, b, c, d):
    """The C function at `address` called with (a, b, c, d): int64 for a pointer or a size (the x86-64
    and AArch64 ABIs pass them alike), float64 for a double, int32 for an int; returns its int status."""
    arguments = (a, b, c, d)
    if not all(isinstance(t, (types.Integer, types.Float)) for t in arguments):
        return None

    def codegen(context, builder, signature, args):
        lowered = [context.get_value_type(t) for t in signature.args[1:]]
        function = builder.inttoptr(args[0], ir.FunctionType(ir.IntType(32), lowered).as_pointer())
        return builder.sext(builder.call(function, args[1:]), ir.IntType(64))

    return types.int64(address, *arguments), codegen
