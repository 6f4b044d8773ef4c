"""sin and cos four lanes at a time, through glibc's vector math library (libmvec); and one at a time, the same.

LLVM vectorizes the lane loops of the batch kernels (sim/kernels/batch_lanes.py) into 4-wide AVX2 arithmetic on its
own, but not ``math.sin``/``math.cos``: numba's vector-math route is Intel's SVML, which the PyPI build of
llvmlite does not carry (``llvmlite.binding.targets.has_svml()`` is False here), so a <4 x double> sin is split
back into four calls of libm's scalar sin.  glibc ships the same functions vectorized (libmvec, the x86-64
vector ABI: ``_ZGVdN4v_sin`` is sin on a ymm register of four doubles, under 4 ulp); ``sin_block`` and
``cos_block`` call them on a block of lanes, four at a time.  Where libmvec or AVX2 is missing the same
functions loop over ``math.sin``/``math.cos`` (the same results to a few ulp, at scalar speed).

The block length must be a multiple of ``LANES``.

``sin`` and ``cos`` (one value) are the same libmvec functions on a register holding the value four times,
and every model in sim/ takes its sines from them (sim/physics/dynamics.py, sim/physics/drivetrain.py): the robot's
physics quantizes (whole-percent PWM, whole-degree tachos), so a sine one ulp off flips a rounding now and then
and two runs part ways within seconds; with one sine everywhere the lane kernels and the step-by-step
plants agree bit for bit on identical arithmetic, and to 1e-9 where a kernel reorders it.
"""
from __future__ import annotations

import math
import platform

import llvmlite.binding as llvm
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

from sim.jit import compiled

Vector = NDArray[np.float64]

LANES = 4                                       # doubles in an AVX2 register


@compiled
def block_width(n: int, most: int) -> int:
    """Lanes per block for n runs in blocks of at most ``most`` lanes: as few blocks as that allows, of even
    size, each rounded up to whole vector registers.  (A block's last lanes repeat its last run: 100 robots in
    blocks of 64 were 64 + 36 padded to 64, 128 lanes' work; two blocks of 52 are 104.)  A lane's arithmetic
    does not depend on its block or its place in it, so the results do not depend on the width."""
    blocks = max(1, (n + most - 1) // most)
    per = (n + blocks - 1) // blocks
    return max(1, (per + LANES - 1) // LANES) * LANES


def _libmvec_available() -> bool:
    if platform.machine() not in ("x86_64", "AMD64") or not llvm.get_host_cpu_features().get("avx2", False):
        return False
    try:
        llvm.load_library_permanently("libmvec.so.1")
    except RuntimeError:
        return False
    return True


USING_LIBMVEC = _libmvec_available()


def _vector_call(symbol: str):  # type: ignore[no-untyped-def]
    """An intrinsic ``f(src, dst, i)``: dst[i:i+4] = symbol(src[i:i+4]) for float64 arrays."""
    @intrinsic
    def call(typingctx, src, dst, i):  # type: ignore[no-untyped-def]
        if not (isinstance(src, types.Array) and isinstance(dst, types.Array) and src.dtype == types.float64
                and dst.dtype == types.float64 and isinstance(i, types.Integer)):
            return None

        def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
            src_ary = context.make_array(sig.args[0])(context, builder, args[0])
            dst_ary = context.make_array(sig.args[1])(context, builder, args[1])
            vec = ir.VectorType(ir.DoubleType(), LANES)
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vec, [vec]), symbol)  # type: ignore[no-untyped-call]
            index = context.cast(builder, args[2], sig.args[2], types.intp)
            src_ptr = builder.bitcast(builder.gep(src_ary.data, [index]), vec.as_pointer())
            dst_ptr = builder.bitcast(builder.gep(dst_ary.data, [index]), vec.as_pointer())
            builder.store(builder.call(fn, [builder.load(src_ptr, align=8)]), dst_ptr, align=8)
            return context.get_dummy_value()
        return types.none(src, dst, i), codegen
    return call


def _scalar_call(symbol: str):  # type: ignore[no-untyped-def]
    """An intrinsic ``f(x)`` of one float64: lane 0 of symbol applied to (x, x, x, x)."""
    @intrinsic
    def call(typingctx, x):  # type: ignore[no-untyped-def]
        if not isinstance(x, types.Float):
            return None

        def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
            vec = ir.VectorType(ir.DoubleType(), LANES)
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vec, [vec]), symbol)  # type: ignore[no-untyped-call]
            value = context.cast(builder, args[0], sig.args[0], types.float64)
            lanes = ir.Constant(vec, ir.Undefined)
            for lane in range(LANES):
                lanes = builder.insert_element(lanes, value, ir.Constant(ir.IntType(32), lane))
            return builder.extract_element(builder.call(fn, [lanes]), ir.Constant(ir.IntType(32), 0))
        return types.float64(x), codegen
    return call


_sin4 = _vector_call("_ZGVdN4v_sin")
_cos4 = _vector_call("_ZGVdN4v_cos")
_sin1 = _scalar_call("_ZGVdN4v_sin")
_cos1 = _scalar_call("_ZGVdN4v_cos")


if USING_LIBMVEC:
    @compiled
    def sin(x: float) -> float:
        """sin(x), libmvec's (the lanes' own function)."""
        return _sin1(x)  # type: ignore[no-any-return]

    @compiled
    def cos(x: float) -> float:
        """cos(x), libmvec's (the lanes' own function)."""
        return _cos1(x)  # type: ignore[no-any-return]

    @compiled
    def sin_block(x: Vector, out: Vector) -> None:
        """out[:] = sin(x), four lanes per call of libmvec."""
        for i in range(0, x.shape[0], LANES):
            _sin4(x, out, i)

    @compiled
    def cos_block(x: Vector, out: Vector) -> None:
        """out[:] = cos(x), four lanes per call of libmvec."""
        for i in range(0, x.shape[0], LANES):
            _cos4(x, out, i)
else:
    @compiled
    def sin(x: float) -> float:
        """sin(x) (no libmvec here: libm's, as the lanes use)."""
        return math.sin(x)

    @compiled
    def cos(x: float) -> float:
        """cos(x) (no libmvec here: libm's, as the lanes use)."""
        return math.cos(x)

    @compiled
    def sin_block(x: Vector, out: Vector) -> None:
        """out[:] = sin(x) (no libmvec here: libm, one lane at a time)."""
        for i in range(x.shape[0]):
            out[i] = math.sin(x[i])

    @compiled
    def cos_block(x: Vector, out: Vector) -> None:
        """out[:] = cos(x) (no libmvec here: libm, one lane at a time)."""
        for i in range(x.shape[0]):
            out[i] = math.cos(x[i])
