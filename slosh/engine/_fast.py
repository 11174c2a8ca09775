"""The fast integrator: scipy's DOP853 and solve_ivp's event handling, compiled by numba.

The physics is not restated here: the right-hand side, the constraint monitor and the
event functions are the `_kernels` functions themselves, compiled into the stepper.
Only the stepping is new, and it follows scipy step for step so that the two engines
take the same steps and agree to round-off:

- `scipy.integrate._ivp.rk.DOP853`: the same coefficient tables, the combined 5th/3rd
  order error norm, the step-size controller (SAFETY 0.9, factors 0.2 .. 10, exponent
  -1/8, no growth right after a rejection), `common.select_initial_step`, and the 7th
  order dense output built from three extra stages (`_dense_output_impl`).
- `scipy.integrate._ivp.ivp.solve_ivp`'s event handling: sign changes with direction
  (`find_active_events`), roots located by Brent's method on the dense output with
  xtol = rtol = 4 eps (`solve_event_equation`, scipy's C `brentq`), the earliest
  terminal root ends the segment and later roots of that step are dropped
  (`handle_events`); output points from the dense output (`t_eval`). On top of it,
  the events are evaluated at the step's interior nodes too (`_events.py`: the
  excursion and graze checks), exactly as the reference evaluates them.
- the reference's monitor: accepted steps, the largest |C| and the largest held tension
  at each accepted step's end while on the wall, and the attitude re-orthonormalized
  after each accepted step and in every state the segment reports (outputs, roots:
  `_kernels.orthonormalize_attitude`).

Function evaluations are counted as solve_ivp counts them (one at the start, one for
the initial step selection, twelve per attempted step, three per dense output built),
and the step cap (`model.max_step`) is applied as scipy applies it.

The kernels compiled here give bit-identical values to the same kernels run by the
reference in Python. The stepping sums stage combinations in index order where numpy
calls BLAS (another summation order, fused multiply-adds), so the two engines differ
by round-off in each step: the same steps, summaries equal to ~1e-10 in well-posed
runs (tests/engine/test_cross_validation.py).

numba compiles with `cache=True` (see PHYSICS_SHA256): `warm_up()` in the package compiles (or loads) every
function once, when a worker starts, never inside a run's timing.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from types import SimpleNamespace

import numba
import numpy as np
from numba.core import cgutils, types
from numba.extending import intrinsic
from scipy.integrate._ivp import dop853_coefficients as _coef

from . import _events as ev
from . import _kernels as k
from ._events import LAST_NODE, N_NODES, NODE_C
from ._limits import HALT_INTERRUPT, HALT_NUMERICAL, HALT_STEP_LIMIT
from ._model import Model
from ._segment import OBSERVER_NAMES, SegmentResult

# numba keys this module's on-disk cache on this file alone, while the functions here
# compile in the kernels of _kernels.py and the event functions of _events.py. So their
# digest is recorded here (a test keeps it current): updating it changes this file,
# which invalidates the cache; an edit of either without it turns the cache off rather
# than loading stale physics.
PHYSICS_SOURCES = (Path(k.__file__), Path(ev.__file__))
PHYSICS_SHA256 = "c117cc527bfd1d3dc422bbbb4df3704cd0c1c8c5af1cc98873e033c3f6d1b2c6"
_CACHE = hashlib.sha256(b"".join(path.read_bytes() for path in PHYSICS_SOURCES)).hexdigest() == PHYSICS_SHA256

# --- DOP853 tables (numba freezes global arrays as constants) -------------------------
N_STAGES = _coef.N_STAGES  # 12
N_STAGES_EXTENDED = _coef.N_STAGES_EXTENDED  # 16
INTERPOLATOR_POWER = _coef.INTERPOLATOR_POWER  # 7
A = np.ascontiguousarray(_coef.A, dtype=np.float64)
B = np.ascontiguousarray(_coef.B, dtype=np.float64)
C = np.ascontiguousarray(_coef.C, dtype=np.float64)
E3 = np.ascontiguousarray(_coef.E3, dtype=np.float64)
E5 = np.ascontiguousarray(_coef.E5, dtype=np.float64)
D = np.ascontiguousarray(_coef.D, dtype=np.float64)
# 1-row tables, so that every combination indexes a 2-D table (no array views in the loop)
B_ROW = B.reshape(1, -1).copy()
E5_ROW = E5.reshape(1, -1).copy()
E3_ROW = E3.reshape(1, -1).copy()

SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
ERROR_EXPONENT = -1.0 / (7 + 1)  # DOP853's error_estimator_order is 7
EPS = float(np.finfo(float).eps)
BRENT_TOL = 4.0 * EPS
BRENT_MAXITER = 100

# Segment status codes returned by the compiled loop: the halts are the run limits of
# _limits.py (the stop flag raised, read before each step and each retry of one;
# solver.max_steps reached) and a non-finite number (NUMERICAL, ist[IS_NON_FINITE] says which).
OK, FAILED, NEED_ROOM, STOP_REQUESTED, STEP_LIMIT, NUMERICAL = 0, -1, 1, 2, 3, 4
HALTS = {STOP_REQUESTED: HALT_INTERRUPT, STEP_LIMIT: HALT_STEP_LIMIT, NUMERICAL: HALT_NUMERICAL}
# What one call of `_step_impl` ended with.
STEP_ACCEPTED, STEP_TOO_SMALL, STEP_STOPPED, STEP_NAN_ERROR, STEP_NAN_SIZE = range(5)
# What went non-finite (ist[IS_NON_FINITE]), in words for NumericalError.
NON_FINITE_NONE, NON_FINITE_START, NON_FINITE_ERROR, NON_FINITE_STEP = range(4)
NON_FINITE_WHAT = {
    NON_FINITE_START: "the segment's initial state or its derivative",
    NON_FINITE_ERROR: "the error estimate of every step size tried (a stage's state or derivative)",
    NON_FINITE_STEP: "the step size",
}

# The step loop's carried state between `_march` calls: floats in st, integers in ist
# (IS_Y, IS_Y_OLD, IS_Y_NEW: the rows of the work array that hold y, y_old, y_new).
ST_T, ST_H_ABS, ST_T_END, ST_MAX_C, ST_MAX_TENSION, ST_MAX_SPEED = range(6)
IS_STEPS, IS_NFEV, IS_N_OUT, IS_N_ROOT, IS_T_EVAL_I, IS_TERMINAL_EV, IS_Y, IS_Y_OLD, IS_Y_NEW = range(9)
IS_NON_FINITE = 9  # what went non-finite (NON_FINITE_*), for a NUMERICAL halt
N_WORK = 12  # rows of the work array: ytmp, ybuf, three state rows, f, two spare, err5, err3

# The stepping buffers are `padded_width(n)` wide, n the state's length rounded up to
# whole SIMD vectors (32 for one tank's 31): the unrolled combinations then run with no
# scalar remainder. The padding columns stay 0 throughout (f never writes them,
# combinations of zeros are zeros, their atol is 1) and no norm or result reads them.
SIMD_WIDTH = 4


def padded_width(n: int) -> int:
    """The width of the stepping buffers for a state of length n."""
    return -(-n // SIMD_WIDTH) * SIMD_WIDTH


@intrinsic
def _void_pointer(typingctx, address):
    """The integer `address` as a void pointer (for numba.carray)."""
    sig = types.voidptr(address)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return sig, codegen


@intrinsic
def _load_acquire(typingctx, flag):
    """flag[0] of an int64 array, read with an atomic (acquire) load.

    Another thread sets the flag while the step loop runs without the GIL; an atomic
    load is never hoisted out of the loop or cached in a register, so every step sees
    the flag's current value.
    """
    sig = types.int64(flag)

    def codegen(context, builder, signature, args):
        array = context.make_array(signature.args[0])(context, builder, args[0])
        return builder.load_atomic(array.data, "acquire", 8)

    return sig, codegen


@numba.njit(cache=_CACHE, error_model="numpy")
def _raw(a):
    """A view of contiguous `a` that carries no reference count.

    Every kernel call takes its arrays by reference and numba counts each one
    (an atomic increment and decrement per argument per call, about a third of the
    run time); views without a meminfo skip that. The caller keeps `a` alive.
    """
    return numba.carray(_void_pointer(a.ctypes.data), a.shape, np.float64)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _norm(x, n):
    """scipy's RMS norm over the n state components: np.linalg.norm(x) / sqrt(n)."""
    s = 0.0
    for i in range(n):
        s += x[i] * x[i]
    return math.sqrt(s) / math.sqrt(n)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _select_initial_step(y, f, interval, rtol, atol, max_step, scale, ytmp, ybuf, p, u, mode, ws, n):
    """scipy's common.select_initial_step for DOP853 (error order 7): the first step's size,
    from f(y) and one more evaluation (into ybuf); `interval` is t1 - t0."""
    interval = abs(interval)
    for i in range(n):
        scale[i] = atol[i] + abs(y[i]) * rtol
    for i in range(n):
        ytmp[i] = y[i] / scale[i]
    d0 = _norm(ytmp, n)
    for i in range(n):
        ytmp[i] = f[i] / scale[i]
    d1 = _norm(ytmp, n)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    h0 = min(h0, interval)
    for i in range(n):
        ytmp[i] = y[i] + h0 * f[i]
    k.rhs_into_and_wall(ytmp, p, u, mode, ybuf, ws)
    for i in range(n):
        ytmp[i] = (ybuf[i] - f[i]) / scale[i]
    d2 = _norm(ytmp, n) / h0
    h1 = max(1e-6, h0 * 1e-3) if d1 <= 1e-15 and d2 <= 1e-15 else (0.01 / max(d1, d2)) ** (1 / (7 + 1))
    return min(100 * h0, h1, interval, max_step)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _dense_eval(t, t_old, h, y_old, F, out):
    """Dop853DenseOutput._call_impl at one time, into `out`.

    Horner's scheme in x and 1 - x over F[6] .. F[0], as scipy forms it row by row,
    here kept in a register per component.
    """
    x = (t - t_old) / h
    x1 = 1 - x
    for i in range(out.size):
        v = 0.0
        v = (v + F[6, i]) * x
        v = (v + F[5, i]) * x1
        v = (v + F[4, i]) * x
        v = (v + F[3, i]) * x1
        v = (v + F[2, i]) * x
        v = (v + F[1, i]) * x1
        v = (v + F[0, i]) * x
        out[i] = v + y_old[i]


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _brent_fun(t, kind, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius, ws):
    _dense_eval(t, t_old, h, y_old, F, ybuf)
    return ev.event_value(kind, ybuf, p, u, mode, stop_radius, ws)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _brentq(kind, xa, xb, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius, ws):
    """scipy.optimize.brentq (its C implementation), xtol = rtol = 4 eps, 100 iterations."""
    xtol = BRENT_TOL
    rtol = BRENT_TOL
    xpre = xa
    xcur = xb
    xblk = 0.0
    fblk = 0.0
    spre = 0.0
    scur = 0.0
    fpre = _brent_fun(xpre, kind, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius, ws)
    fcur = _brent_fun(xcur, kind, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius, ws)
    if fpre == 0.0:
        return xpre
    if fcur == 0.0:
        return xcur
    if (math.copysign(1.0, fpre) < 0.0) == (math.copysign(1.0, fcur) < 0.0):
        return xcur  # no sign change: cannot happen for an active event
    for _ in range(BRENT_MAXITER):
        if (
            fpre != 0.0
            and fcur != 0.0
            and ((math.copysign(1.0, fpre) < 0.0) != (math.copysign(1.0, fcur) < 0.0))
        ):
            xblk = xpre
            fblk = fpre
            spre = xcur - xpre
            scur = spre
        if abs(fblk) < abs(fcur):
            xpre = xcur
            xcur = xblk
            xblk = xpre
            fpre = fcur
            fcur = fblk
            fblk = fpre
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
                spre = scur
                scur = stry
            else:
                spre = sbis
                scur = sbis
        else:
            spre = sbis
            scur = sbis
        xpre = xcur
        fpre = fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0 else -delta
        fcur = _brent_fun(xcur, kind, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius, ws)
    return xcur


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _combine(K, table, row, n_terms, out):
    """out[i] = sum_j K[j, i] table[row, j], j ascending, as np.dot(K[:n].T, coef[:n]) forms it.

    Zero coefficients are skipped: adding an exact zero leaves every sum unchanged.
    Rows are indexed, never sliced: array views cost reference counting in the loop.
    """
    for i in range(out.size):
        out[i] = 0.0
    for j in range(n_terms):
        c = table[row, j]
        if c != 0.0:
            for i in range(out.size):
                out[i] += K[j, i] * c


# --- BEGIN GENERATED (scripts/dop853_source.py) ---


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_1(K, h, y, ytmp):
    """ytmp = y + (K[:1]^T A[1, :1]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * 0.05260015195876773
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_2(K, h, y, ytmp):
    """ytmp = y + (K[:2]^T A[2, :2]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * 0.0197250569845379
        a += K[1, i] * 0.0591751709536137
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_3(K, h, y, ytmp):
    """ytmp = y + (K[:3]^T A[3, :3]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * 0.02958758547680685
        a += K[2, i] * 0.08876275643042054
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_4(K, h, y, ytmp):
    """ytmp = y + (K[:4]^T A[4, :4]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * 0.2413651341592667
        a += K[2, i] * -0.8845494793282861
        a += K[3, i] * 0.924834003261792
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_5(K, h, y, ytmp):
    """ytmp = y + (K[:5]^T A[5, :5]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * 0.037037037037037035
        a += K[3, i] * 0.17082860872947386
        a += K[4, i] * 0.12546768756682242
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_6(K, h, y, ytmp):
    """ytmp = y + (K[:6]^T A[6, :6]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * 0.037109375
        a += K[3, i] * 0.17025221101954405
        a += K[4, i] * 0.06021653898045596
        a += K[5, i] * -0.017578125
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_7(K, h, y, ytmp):
    """ytmp = y + (K[:7]^T A[7, :7]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * 0.03709200011850479
        a += K[3, i] * 0.17038392571223998
        a += K[4, i] * 0.10726203044637328
        a += K[5, i] * -0.015319437748624402
        a += K[6, i] * 0.008273789163814023
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_8(K, h, y, ytmp):
    """ytmp = y + (K[:8]^T A[8, :8]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * 0.6241109587160757
        a += K[3, i] * -3.3608926294469414
        a += K[4, i] * -0.868219346841726
        a += K[5, i] * 27.59209969944671
        a += K[6, i] * 20.154067550477894
        a += K[7, i] * -43.48988418106996
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_9(K, h, y, ytmp):
    """ytmp = y + (K[:9]^T A[9, :9]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * 0.47766253643826434
        a += K[3, i] * -2.4881146199716677
        a += K[4, i] * -0.590290826836843
        a += K[5, i] * 21.230051448181193
        a += K[6, i] * 15.279233632882423
        a += K[7, i] * -33.28821096898486
        a += K[8, i] * -0.020331201708508627
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_10(K, h, y, ytmp):
    """ytmp = y + (K[:10]^T A[10, :10]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * -0.9371424300859873
        a += K[3, i] * 5.186372428844064
        a += K[4, i] * 1.0914373489967295
        a += K[5, i] * -8.149787010746927
        a += K[6, i] * -18.52006565999696
        a += K[7, i] * 22.739487099350505
        a += K[8, i] * 2.4936055526796523
        a += K[9, i] * -3.0467644718982196
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_11(K, h, y, ytmp):
    """ytmp = y + (K[:11]^T A[11, :11]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * 2.273310147516538
        a += K[3, i] * -10.53449546673725
        a += K[4, i] * -2.0008720582248625
        a += K[5, i] * -17.9589318631188
        a += K[6, i] * 27.94888452941996
        a += K[7, i] * -2.8589982771350235
        a += K[8, i] * -8.87285693353063
        a += K[9, i] * 12.360567175794303
        a += K[10, i] * 0.6433927460157636
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_13(K, h, y, ytmp):
    """ytmp = y + (K[:13]^T A[13, :13]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * 0.056167502283047954
        a += K[6, i] * 0.25350021021662483
        a += K[7, i] * -0.2462390374708025
        a += K[8, i] * -0.12419142326381637
        a += K[9, i] * 0.15329179827876568
        a += K[10, i] * 0.00820105229563469
        a += K[11, i] * 0.007567897660545699
        a += K[12, i] * -0.008298
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_14(K, h, y, ytmp):
    """ytmp = y + (K[:14]^T A[14, :14]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * 0.03183464816350214
        a += K[5, i] * 0.028300909672366776
        a += K[6, i] * 0.053541988307438566
        a += K[7, i] * -0.05492374857139099
        a += K[10, i] * -0.00010834732869724932
        a += K[11, i] * 0.0003825710908356584
        a += K[12, i] * -0.00034046500868740456
        a += K[13, i] * 0.1413124436746325
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_15(K, h, y, ytmp):
    """ytmp = y + (K[:15]^T A[15, :15]) h."""
    for i in range(ytmp.size):
        a = 0.0
        a += K[0, i] * -0.42889630158379194
        a += K[5, i] * -4.697621415361164
        a += K[6, i] * 7.683421196062599
        a += K[7, i] * 4.06898981839711
        a += K[8, i] * 0.3567271874552811
        a += K[12, i] * -0.0013990241651590145
        a += K[13, i] * 2.9475147891527724
        a += K[14, i] * -9.15095847217987
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _rk_stages(K, h, y, ytmp, p, u, mode, ws, kinds, stop_radius, node_g, node_rate):
    """Stages 1 .. 11 of rk_step into K (K[0] = f(y) already there).

    At each interior stage (a node of the step, _events.NODE_ROW) the event functions are
    evaluated from the stage's own right-hand side into its row of node_g."""
    _stage_state_1(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[1], ws)
    _stage_state_2(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[2], ws)
    _stage_state_3(K, h, y, ytmp)
    a_bm = k.rhs_into_and_wall(ytmp, p, u, mode, K[3], ws)
    _node_values(kinds, ytmp, p, stop_radius, a_bm, ws, node_g, node_rate, 1)
    _stage_state_4(K, h, y, ytmp)
    a_bm = k.rhs_into_and_wall(ytmp, p, u, mode, K[4], ws)
    _node_values(kinds, ytmp, p, stop_radius, a_bm, ws, node_g, node_rate, 3)
    _stage_state_5(K, h, y, ytmp)
    a_bm = k.rhs_into_and_wall(ytmp, p, u, mode, K[5], ws)
    _node_values(kinds, ytmp, p, stop_radius, a_bm, ws, node_g, node_rate, 5)
    _stage_state_6(K, h, y, ytmp)
    a_bm = k.rhs_into_and_wall(ytmp, p, u, mode, K[6], ws)
    _node_values(kinds, ytmp, p, stop_radius, a_bm, ws, node_g, node_rate, 2)
    _stage_state_7(K, h, y, ytmp)
    a_bm = k.rhs_into_and_wall(ytmp, p, u, mode, K[7], ws)
    _node_values(kinds, ytmp, p, stop_radius, a_bm, ws, node_g, node_rate, 4)
    _stage_state_8(K, h, y, ytmp)
    a_bm = k.rhs_into_and_wall(ytmp, p, u, mode, K[8], ws)
    _node_values(kinds, ytmp, p, stop_radius, a_bm, ws, node_g, node_rate, 7)
    _stage_state_9(K, h, y, ytmp)
    a_bm = k.rhs_into_and_wall(ytmp, p, u, mode, K[9], ws)
    _node_values(kinds, ytmp, p, stop_radius, a_bm, ws, node_g, node_rate, 6)
    _stage_state_10(K, h, y, ytmp)
    a_bm = k.rhs_into_and_wall(ytmp, p, u, mode, K[10], ws)
    _node_values(kinds, ytmp, p, stop_radius, a_bm, ws, node_g, node_rate, 8)
    _stage_state_11(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[11], ws)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _dense_stages(K, h, y_old, ytmp, p, u, mode, ws):
    """The dense output's extra stages 13 .. 15 into K."""
    _stage_state_13(K, h, y_old, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[13], ws)
    _stage_state_14(K, h, y_old, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[14], ws)
    _stage_state_15(K, h, y_old, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[15], ws)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _rk_solution(K, h, y, y_new):
    """y_new = y + h K[:12]^T B."""
    for i in range(y_new.size):
        b = 0.0
        b += K[0, i] * 0.054293734116568765
        b += K[5, i] * 4.450312892752409
        b += K[6, i] * 1.8915178993145003
        b += K[7, i] * -5.801203960010585
        b += K[8, i] * 0.3111643669578199
        b += K[9, i] * -0.1521609496625161
        b += K[10, i] * 0.20136540080403034
        b += K[11, i] * 0.04471061572777259
        y_new[i] = y[i] + h * b


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _rk_error_sums(K, y, y_new, atol, rtol, e5, e3, n):
    """sum (err5 / scale)^2 and sum (err3 / scale)^2 of _estimate_error_norm, i ascending.

    The scaled errors first, all padded columns into e5 and e3 (a loop the compiler
    vectorizes), then the two sums over the n state components in index order."""
    for i in range(e5.size):
        sc = atol[i] + max(abs(y[i]), abs(y_new[i])) * rtol
        a5 = 0.0
        a5 += K[0, i] * 0.01312004499419488
        a5 += K[5, i] * -1.2251564463762044
        a5 += K[6, i] * -0.4957589496572502
        a5 += K[7, i] * 1.6643771824549864
        a5 += K[8, i] * -0.35032884874997366
        a5 += K[9, i] * 0.3341791187130175
        a5 += K[10, i] * 0.08192320648511571
        a5 += K[11, i] * -0.022355307863886294
        a3 = 0.0
        a3 += K[0, i] * -0.18980075407240762
        a3 += K[5, i] * 4.450312892752409
        a3 += K[6, i] * 1.8915178993145003
        a3 += K[7, i] * -5.801203960010585
        a3 += K[8, i] * -0.4226823213237919
        a3 += K[9, i] * -0.1521609496625161
        a3 += K[10, i] * 0.20136540080403034
        a3 += K[11, i] * 0.02265179219836082
        e5[i] = a5 / sc
        e3[i] = a3 / sc
    s5 = 0.0
    s3 = 0.0
    for i in range(n):
        s5 += e5[i] * e5[i]
        s3 += e3[i] * e3[i]
    return s5, s3


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _dense_rows(K, h, F):
    """F[3 + r] = h K^T D[r], r = 0 .. 3."""
    for i in range(F.shape[1]):
        d0 = 0.0
        d0 += K[0, i] * -8.428938276109013
        d0 += K[5, i] * 0.5667149535193777
        d0 += K[6, i] * -3.0689499459498917
        d0 += K[7, i] * 2.38466765651207
        d0 += K[8, i] * 2.117034582445028
        d0 += K[9, i] * -0.871391583777973
        d0 += K[10, i] * 2.2404374302607883
        d0 += K[11, i] * 0.6315787787694688
        d0 += K[12, i] * -0.08899033645133331
        d0 += K[13, i] * 18.148505520854727
        d0 += K[14, i] * -9.194632392478356
        d0 += K[15, i] * -4.436036387594894
        F[3, i] = h * d0
        d1 = 0.0
        d1 += K[0, i] * 10.427508642579134
        d1 += K[5, i] * 242.28349177525817
        d1 += K[6, i] * 165.20045171727028
        d1 += K[7, i] * -374.5467547226902
        d1 += K[8, i] * -22.113666853125306
        d1 += K[9, i] * 7.733432668472264
        d1 += K[10, i] * -30.674084731089398
        d1 += K[11, i] * -9.332130526430229
        d1 += K[12, i] * 15.697238121770845
        d1 += K[13, i] * -31.139403219565178
        d1 += K[14, i] * -9.35292435884448
        d1 += K[15, i] * 35.81684148639408
        F[4, i] = h * d1
        d2 = 0.0
        d2 += K[0, i] * 19.985053242002433
        d2 += K[5, i] * -387.0373087493518
        d2 += K[6, i] * -189.17813819516758
        d2 += K[7, i] * 527.8081592054236
        d2 += K[8, i] * -11.57390253995963
        d2 += K[9, i] * 6.8812326946963
        d2 += K[10, i] * -1.0006050966910838
        d2 += K[11, i] * 0.7777137798053443
        d2 += K[12, i] * -2.778205752353508
        d2 += K[13, i] * -60.19669523126412
        d2 += K[14, i] * 84.32040550667716
        d2 += K[15, i] * 11.99229113618279
        F[5, i] = h * d2
        d3 = 0.0
        d3 += K[0, i] * -25.69393346270375
        d3 += K[5, i] * -154.18974869023643
        d3 += K[6, i] * -231.5293791760455
        d3 += K[7, i] * 357.6391179106141
        d3 += K[8, i] * 93.40532418362432
        d3 += K[9, i] * -37.45832313645163
        d3 += K[10, i] * 104.0996495089623
        d3 += K[11, i] * 29.8402934266605
        d3 += K[12, i] * -43.53345659001114
        d3 += K[13, i] * 96.32455395918828
        d3 += K[14, i] * -39.17726167561544
        d3 += K[15, i] * -149.72683625798564
        F[6, i] = h * d3


# --- END GENERATED ---


# --- one step: RungeKutta._step_impl, rk_step, _estimate_error_norm --------------------
@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False, inline="always")
def _node_values(kinds, y, p, stop_radius, a_bm, ws, node_g, node_rate, row):
    """The event functions at node `row` of the step (and each free particle's dC/dt), from f(y)'s values."""
    ev.event_values_from(kinds, y, p, stop_radius, a_bm, ws, node_g, node_rate, row)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False, inline="always")
def _rk_step(K, h, y, y_new, ytmp, f, p, u, mode, ws, kinds, stop_radius, node_g, node_rate):
    """rk_step: the twelve stages, y_new, and f(y_new) into K[12]; returns a_bm at y_new (ws: the rest)."""
    for i in range(f.size):
        K[0, i] = f[i]
    _rk_stages(K, h, y, ytmp, p, u, mode, ws, kinds, stop_radius, node_g, node_rate)
    _rk_solution(K, h, y, y_new)
    return k.rhs_into_and_wall(y_new, p, u, mode, K[N_STAGES], ws)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False, inline="always")
def _estimate_error_norm(K, h, y, y_new, atol, rtol, err5, err3, n):
    """DOP853._estimate_error_norm: the 5th-order error, corrected by the 3rd-order one."""
    s5, s3 = _rk_error_sums(K, y, y_new, atol, rtol, err5, err3, n)
    err5_norm_2 = math.sqrt(s5) ** 2
    err3_norm_2 = math.sqrt(s3) ** 2
    if err5_norm_2 == 0 and err3_norm_2 == 0:
        return 0.0
    denom = err5_norm_2 + 0.01 * err3_norm_2
    return abs(h) * err5_norm_2 / math.sqrt(denom * n)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False, inline="always")
def _step_factor(error_norm, rejected):
    """The step-size controller: what h_abs is multiplied by after an attempt.

    Branched as SciPy's RungeKutta._step_impl is, on `error_norm < 1`: a NaN norm is a
    rejection, shrunk by max(MIN_FACTOR, NaN) = MIN_FACTOR (numba's max, as Python's,
    keeps its first argument against a NaN). Branched on `error_norm >= 1`, a NaN took
    the accepted branch's factor, min(MAX_FACTOR, NaN) = 10 then 1: the step never shrank
    and the attempt was retried for ever.
    """
    if error_norm < 1:
        factor = MAX_FACTOR if error_norm == 0 else min(MAX_FACTOR, SAFETY * error_norm**ERROR_EXPONENT)
        return min(1.0, factor) if rejected else factor
    return max(MIN_FACTOR, SAFETY * error_norm**ERROR_EXPONENT)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False, inline="always")
def _step_impl(
    t, h_abs, t1, max_step, rtol, atol, K, y, y_new, ytmp, f, err5, err3,
    p, u, mode, ws, kinds, stop_radius, node_g, node_rate, n, stop_flag,
):  # fmt: skip
    """RungeKutta._step_impl: attempts until one is accepted.

    Returns (STEP_*, t_new, h, next h_abs, attempts, a_bm at y_new); ws holds the rest of
    what f(y_new) found there. Every retry ends: a rejected attempt shrinks the step by
    SAFETY or more (MIN_FACTOR for a NaN error norm, as SciPy) until one is accepted or the
    step is under min_step, at most a few hundred attempts: STEP_TOO_SMALL, or
    STEP_NAN_ERROR when the last attempt's error norm was NaN (a stage's state or
    derivative non-finite at every step size tried). The stop flag is read before every
    retry (STEP_STOPPED), and a NaN step size is STEP_NAN_SIZE.
    """
    min_step = 10 * abs(np.nextafter(t, np.inf) - t)
    if h_abs > max_step:
        h_abs = max_step
    elif h_abs < min_step:
        h_abs = min_step
    rejected = False
    nan_error = False
    attempts = 0
    while True:
        if h_abs != h_abs:
            return STEP_NAN_SIZE, t, 0.0, h_abs, attempts, (0.0, 0.0, 0.0)
        if h_abs < min_step:
            outcome = STEP_NAN_ERROR if nan_error else STEP_TOO_SMALL
            return outcome, t, 0.0, h_abs, attempts, (0.0, 0.0, 0.0)
        t_new = t + h_abs
        if t_new - t1 > 0:
            t_new = t1
        h = t_new - t
        h_abs = abs(h)
        a_bm = _rk_step(K, h, y, y_new, ytmp, f, p, u, mode, ws, kinds, stop_radius, node_g, node_rate)
        attempts += 1
        error_norm = _estimate_error_norm(K, h, y, y_new, atol, rtol, err5, err3, n)
        nan_error = error_norm != error_norm
        h_abs *= _step_factor(error_norm, rejected)
        if error_norm < 1:
            return STEP_ACCEPTED, t_new, h, h_abs, attempts, a_bm
        rejected = True
        if _load_acquire(stop_flag) != 0:
            return STEP_STOPPED, t, 0.0, h_abs, attempts, (0.0, 0.0, 0.0)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _dense_table(K, h, y, y_old, f, ytmp, F, p, u, mode, ws):
    """Dop853._dense_output_impl: three extra stages, then the interpolant's F table."""
    _dense_stages(K, h, y_old, ytmp, p, u, mode, ws)
    for i in range(F.shape[1]):
        dyi = y[i] - y_old[i]
        F[0, i] = dyi
        F[1, i] = h * K[0, i] - dyi
        F[2, i] = 2 * dyi - h * (f[i] + K[0, i])
    _dense_rows(K, h, F)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False, inline="always")
def _monitor_wall(max_c, max_speed, max_tension, ws, p, mode):
    """The reference's monitor at an accepted step's end: the largest |C|, normal speed and
    held tension."""
    return k.wall_monitor(max_c, max_speed, max_tension, ws, p, mode)


# --- events of an accepted step: find_active_events, with the interior nodes ----------------
@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _close_look(
    j, kind, direction, only_first, is_contact, node_g, node_rate, dense_g, dense_rate, node_y,
    t_old, t, h, y_old, F, ybuf, p, u, mode, stop_radius, ws, step_j, step_t, n_step,
):  # fmt: skip
    """The event on the dense output at the step's nodes: a root in every bracket with a sign change.

    For the contact, also a maximum of C between two nodes (dC/dt from + to -, located by
    Brent) at which C >= p[P_GRAZE_MIN]: the graze, located between the bracket's start and
    the maximum.
    node_y holds the dense-output states at the interior nodes.
    """
    dense_g[0, j] = node_g[0, j]
    dense_g[LAST_NODE, j] = node_g[LAST_NODE, j]
    for r in range(1, LAST_NODE):
        dense_g[r, j] = ev.event_value(kind, node_y[r], p, u, mode, stop_radius, ws)
    if is_contact:
        tank = ev.event_tank(kind)
        dense_rate[0, j] = node_rate[0, j]
        dense_rate[LAST_NODE, j] = node_rate[LAST_NODE, j]
        for r in range(1, LAST_NODE):
            dense_rate[r, j] = ev.contact_rate(node_y[r], p, tank)
    for r in range(LAST_NODE):
        t_a = t_old + NODE_C[r] * h
        t_b = t if r + 1 == LAST_NODE else t_old + NODE_C[r + 1] * h
        root = math.nan
        if ev.crosses(dense_g[r, j], dense_g[r + 1, j], direction):
            root = _brentq(kind, t_a, t_b, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius, ws)
        elif (
            is_contact
            and dense_rate[r, j] > 0.0
            and dense_rate[r + 1, j] <= 0.0
            and dense_g[r, j] < 0.0
            and dense_g[r + 1, j] < 0.0
        ):
            rate = ev.EV_CONTACT_RATE + ev.TANK_KIND * ev.event_tank(kind)
            t_peak = _brentq(rate, t_a, t_b, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius, ws)
            c_peak = _brent_fun(t_peak, kind, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius, ws)
            if c_peak >= p[k.P_GRAZE_MIN]:
                root = _brentq(kind, t_a, t_peak, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius, ws)
        if root == root:
            step_j[n_step] = j
            step_t[n_step] = root
            n_step += 1
            if only_first:
                break
    return n_step


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _find_active_events(
    kinds, directions, terminal, first_only, watching, contact, node_g, node_rate, dense_g,
    dense_rate, node_y, t_old, t, h, y, y_old, f, K, ytmp, F, ybuf, p, u, mode, ws, stop_radius,
    dense, step_j, step_t,
):  # fmt: skip
    """The roots of the watched events in the accepted step [t_old, t], into step_j/step_t.

    An event whose node values show nothing its end values do not is located as
    solve_ivp locates it (a sign change of its end values, one Brent search over the
    step); the others get `_close_look`. The dense output is built on first need.
    Returns (roots found, dense built).
    """
    n_step = 0
    nodes_ready = False
    for j in range(kinds.size):
        if not watching[j]:
            continue
        is_contact = contact[j]
        if ev.needs_close_look(node_g, j, is_contact, node_rate):
            if not dense:
                _dense_table(K, h, y, y_old, f, ytmp, F, p, u, mode, ws)
                dense = True
            if not nodes_ready:
                for r in range(1, LAST_NODE):
                    _dense_eval(t_old + NODE_C[r] * h, t_old, h, y_old, F, node_y[r])
                nodes_ready = True
            n_step = _close_look(
                j, kinds[j], directions[j], terminal[j] or first_only[j], is_contact, node_g, node_rate,
                dense_g, dense_rate, node_y, t_old, t, h, y_old, F, ybuf, p, u, mode, stop_radius, ws,
                step_j, step_t, n_step,
            )  # fmt: skip
        elif ev.crosses(node_g[0, j], node_g[LAST_NODE, j], directions[j]):
            if not dense:
                _dense_table(K, h, y, y_old, f, ytmp, F, p, u, mode, ws)
                dense = True
            step_j[n_step] = j
            step_t[n_step] = _brentq(
                kinds[j], t_old, t, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius, ws
            )
            n_step += 1
    return n_step, dense


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False, inline="always")
def _any_event(kinds, directions, watching, contact, node_g, node_rate):
    """Whether any watched event may have a root in the step: the cheap test, every step."""
    for j in range(kinds.size):
        if watching[j] and (
            ev.crosses(node_g[0, j], node_g[LAST_NODE, j], directions[j])
            or ev.needs_close_look(node_g, j, contact[j], node_rate)
        ):
            return True
    return False


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False, inline="always")
def _sort_by_time(step_t, n_step, order):
    """np.argsort(kind="stable") of a handful of root times, into order[:n_step] (insertion sort)."""
    for a in range(n_step):
        order[a] = a
    for a in range(1, n_step):
        key = order[a]
        b = a - 1
        while b >= 0 and step_t[order[b]] > step_t[key]:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = key


# --- the step loop ------------------------------------------------------------------------
@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _march(
    p, u, mode, t1, rtol, atol, max_step, t_eval, kinds, directions, terminal, first_only,
    contact, stop_radius, ws, K, F, W, node_g, node_rate, dense_g, dense_rate, node_y,
    step_j, step_t, order_buf, watching, out_t, out_y, root_ev, root_t, root_y, y_end, st, ist,
    stop_flag, max_steps,
):  # fmt: skip
    """The step loop of `_integrate`, on arrays it allocated: no reference counting inside.

    Runs until the segment ends (OK), a terminal event (OK, ist[TERMINAL_EV] >= 0), a
    failure (FAILED), a halt before a step (STOP_REQUESTED: stop_flag[0] was set by
    another thread; STEP_LIMIT: `max_steps` steps taken), or until the root arrays might
    not hold one more step's roots (NEED_ROOM: the caller grows them and calls again).
    Everything the loop carries from step to step lives in st, ist, W, K, node_g,
    node_rate and watching, so a call resumes exactly where the last one stopped.
    """
    n_ev = kinds.size
    n_eval = t_eval.size
    n = y_end.size
    wall = mode != k.MODE_FREE
    t = st[ST_T]
    h_abs = st[ST_H_ABS]
    t_end = st[ST_T_END]
    max_c = st[ST_MAX_C]
    max_tension = st[ST_MAX_TENSION]
    max_speed = st[ST_MAX_SPEED]
    steps = ist[IS_STEPS]
    nfev = ist[IS_NFEV]
    n_out = ist[IS_N_OUT]
    n_root = ist[IS_N_ROOT]
    t_eval_i = ist[IS_T_EVAL_I]
    terminal_ev = ist[IS_TERMINAL_EV]
    iy = ist[IS_Y]
    iold = ist[IS_Y_OLD]
    inew = ist[IS_Y_NEW]
    ytmp = W[0]
    ybuf = W[1]
    y = W[iy]
    y_old = W[iold]
    y_new = W[inew]
    f = W[5]
    err5 = W[8]
    err3 = W[9]
    status = OK
    while True:
        if n_root + n_ev * LAST_NODE > root_t.size:  # a step records at most that many roots
            status = NEED_ROOM
            break
        if steps >= max_steps or _load_acquire(stop_flag) != 0:
            status = STEP_LIMIT if steps >= max_steps else STOP_REQUESTED
            t_end = t
            for i in range(n):
                y_end[i] = y[i]
            break
        outcome, t_new, h, h_abs, attempts, a_bm_new = _step_impl(
            t, h_abs, t1, max_step, rtol, atol, K, y, y_new, ytmp, f, err5, err3,
            p, u, mode, ws, kinds, stop_radius, node_g, node_rate, n, stop_flag,
        )  # fmt: skip
        nfev += N_STAGES * attempts
        if outcome != STEP_ACCEPTED:
            t_end = t
            for i in range(n):
                y_end[i] = y[i]
            if outcome == STEP_TOO_SMALL:
                status = FAILED
            elif outcome == STEP_STOPPED:
                status = STOP_REQUESTED
            else:
                status = NUMERICAL
                ist[IS_NON_FINITE] = NON_FINITE_ERROR if outcome == STEP_NAN_ERROR else NON_FINITE_STEP
            break
        t_old = t
        # y_old <- y <- y_new by passing the three buffers round, no copies
        y_old, y, y_new = y, y_new, y_old
        iy, iold, inew = inew, iy, iold
        for i in range(f.size):
            f[i] = K[N_STAGES, i]
        t = t_new
        finished = t - t1 >= 0

        # --- the monitor and the step end's event values, from f(y)'s own evaluation -----
        steps += 1
        step_c, step_speed, step_tension = 0.0, 0.0, 0.0
        if wall:  # counted below unless a terminal root ends the segment before this step's end
            step_c, step_speed, step_tension = _monitor_wall(0.0, 0.0, 0.0, ws, p, mode)
        # the attitude back onto the rotations first, so that the step end's event values
        # are those of the state the dense output ends at and the next step starts from
        k.orthonormalize_attitude(y)
        _node_values(kinds, y, p, stop_radius, a_bm_new, ws, node_g, node_rate, LAST_NODE)

        # --- events (find_active_events, handle_events) -------------------------------
        t_stop = t
        terminate = False
        dense = False
        if _any_event(kinds, directions, watching, contact, node_g, node_rate):
            n_step, dense = _find_active_events(
                kinds, directions, terminal, first_only, watching, contact, node_g, node_rate,
                dense_g, dense_rate, node_y, t_old, t, h, y, y_old, f, K, ytmp, F, ybuf, p, u, mode,
                ws, stop_radius, dense, step_j, step_t,
            )  # fmt: skip
            if dense:
                nfev += N_STAGES_EXTENDED - N_STAGES - 1
            _sort_by_time(step_t, n_step, order_buf)
            for a in range(n_step):
                j = step_j[order_buf[a]]
                t_root = step_t[order_buf[a]]
                root_ev[n_root] = j
                root_t[n_root] = t_root
                _dense_eval(t_root, t_old, h, y_old, F, root_y[n_root])
                k.orthonormalize_attitude(root_y[n_root])
                if wall:
                    max_c, max_speed = k.wall_violation(max_c, max_speed, root_y[n_root], p, mode)
                n_root += 1
                if first_only[j] and t_root > 0.0:
                    watching[j] = False
                if terminal[j]:  # the earliest terminal root ends the segment there
                    terminate = True
                    terminal_ev = j
                    t_stop = t_root
                    t_end = t_root
                    for i in range(n):
                        y_end[i] = root_y[n_root - 1, i]
                    # and the terminal roots at the same instant are kept beside it (ties)
                    for b in range(a + 1, n_step):
                        j_tie = step_j[order_buf[b]]
                        if terminal[j_tie] and ev.tied(step_t[order_buf[b]], t_root):
                            root_ev[n_root] = j_tie
                            root_t[n_root] = step_t[order_buf[b]]
                            for i in range(n):
                                root_y[n_root, i] = y_end[i]
                            n_root += 1
                    break
        if not terminate:  # the step's end is part of the solution
            max_c = max(max_c, step_c)
            max_speed = max(max_speed, step_speed)
            max_tension = max(max_tension, step_tension)
        for j in range(n_ev):
            node_g[0, j] = node_g[LAST_NODE, j]
            node_rate[0, j] = node_rate[LAST_NODE, j]

        # --- t_eval points up to t_stop (searchsorted side="right") -------------------
        i_new = t_eval_i
        while i_new < n_eval and t_eval[i_new] <= t_stop:
            i_new += 1
        if i_new > t_eval_i:
            if not dense:
                _dense_table(K, h, y, y_old, f, ytmp, F, p, u, mode, ws)
                nfev += N_STAGES_EXTENDED - N_STAGES - 1
                dense = True
            for q in range(t_eval_i, i_new):
                out_t[n_out] = t_eval[q]
                _dense_eval(t_eval[q], t_old, h, y_old, F, out_y[n_out])
                k.orthonormalize_attitude(out_y[n_out])
                if wall:  # the largest |C| counts every point of the solution the run reports
                    max_c, max_speed = k.wall_violation(max_c, max_speed, out_y[n_out], p, mode)
                n_out += 1
            t_eval_i = i_new

        if terminate:
            break
        if finished:
            for i in range(n):
                y_end[i] = y[i]
            break

    st[ST_T] = t
    st[ST_H_ABS] = h_abs
    st[ST_T_END] = t_end
    st[ST_MAX_C] = max_c
    st[ST_MAX_TENSION] = max_tension
    st[ST_MAX_SPEED] = max_speed
    ist[IS_STEPS] = steps
    ist[IS_NFEV] = nfev
    ist[IS_N_OUT] = n_out
    ist[IS_N_ROOT] = n_root
    ist[IS_T_EVAL_I] = t_eval_i
    ist[IS_TERMINAL_EV] = terminal_ev
    ist[IS_Y] = iy
    ist[IS_Y_OLD] = iold
    ist[IS_Y_NEW] = inew
    return status


@numba.njit(cache=_CACHE, error_model="numpy", nogil=True)
def _integrate(
    p, u, mode, t0, y0, t1, rtol, atol, max_step, t_eval, kinds, directions, terminal, first_only,
    contact, stop_radius, ws, K, F, work, stop_flag, max_steps,
):  # fmt: skip
    """One segment, as solve_ivp(method="DOP853", t_eval=..., events=...) integrates it.

    It runs without the GIL (`nogil`), so that the worker's other threads (heartbeat,
    watchdog) run while it computes; `stop_flag` and `max_steps` are the run limits
    (`_march`).

    An event flagged `first_only` is no longer watched once a root of it at t > 0 is
    recorded (FIRST_ONLY observers; it never changes the steps). `contact` flags the
    table's contact events (one per free particle).

    K (16 x w), F (7 x w) and work (N_WORK x w), zeroed, w = padded_width(n), and the
    kernels' workspace ws are scratch arrays the caller owns (and so keeps alive). This
    shell allocates and takes the first evaluations; the step loop (`_march`) works on
    reference-count-free views of them and of p, u.
    """
    n_ev = kinds.size
    n = y0.size
    p = _raw(p)
    u = _raw(u)
    ws = _raw(ws)
    atol = _raw(atol)
    K = _raw(K)
    F = _raw(F)
    W = _raw(work)
    ytmp = W[0]
    ybuf = W[1]
    y = W[2]
    y_old = W[3]
    f = W[5]
    scale = W[7]
    for i in range(n):
        y[i] = y0[i]
        y_old[i] = y0[i]
    node_g = np.empty((N_NODES, n_ev))
    dense_g = np.empty((N_NODES, n_ev))
    node_rate = np.zeros((N_NODES, n_ev))
    dense_rate = np.zeros((N_NODES, n_ev))
    node_y = np.zeros((N_NODES, n))
    step_j = np.empty(n_ev * LAST_NODE, dtype=np.int64)
    step_t = np.empty(n_ev * LAST_NODE)
    order_buf = np.empty(n_ev * LAST_NODE, dtype=np.int64)
    n_eval = t_eval.size
    out_t = np.empty(n_eval)
    out_y = np.empty((n_eval, n))
    cap = 16 + n_ev * LAST_NODE
    root_ev = np.empty(cap, dtype=np.int64)
    root_t = np.empty(cap)
    root_y = np.empty((cap, n))
    watching = np.ones(n_ev, dtype=np.bool_)
    y_end = y0.copy()

    k.rhs_into_and_wall(y, p, u, mode, f, ws)
    nfev = 1
    t = t0
    if t1 == t0:
        return (
            OK, -1, t0, y_end, out_t[:0], out_y[:0], root_ev[:0], root_t[:0], root_y[:0], 0, nfev, 0.0, 0.0,
            0.0, NON_FINITE_NONE,
        )  # fmt: skip
    for i in range(n):
        if not (math.isfinite(y[i]) and math.isfinite(f[i])):
            return (
                NUMERICAL, -1, t0, y_end, out_t[:0], out_y[:0], root_ev[:0], root_t[:0], root_y[:0], 0, nfev,
                0.0, 0.0, 0.0, NON_FINITE_START,
            )  # fmt: skip

    h_abs = _select_initial_step(y, f, t1 - t0, rtol, atol, max_step, scale, ytmp, ybuf, p, u, mode, ws, n)
    nfev += 1

    for j in range(n_ev):
        node_g[0, j] = ev.event_value(kinds[j], y, p, u, mode, stop_radius, ws)
        if contact[j]:
            node_rate[0, j] = ev.contact_rate(y, p, ev.event_tank(kinds[j]))
    st = np.array([t, h_abs, t1, 0.0, 0.0, 0.0])
    ist = np.array([0, nfev, 0, 0, 0, -1, 2, 3, 4, NON_FINITE_NONE], dtype=np.int64)
    while True:
        status = _march(
            p, u, mode, t1, rtol, atol, max_step, t_eval, kinds, directions, terminal, first_only,
            contact, stop_radius, ws, K, F, W, node_g, node_rate, dense_g, dense_rate, node_y,
            step_j, step_t, order_buf, watching, out_t, out_y, root_ev, root_t, root_y, y_end, st, ist,
            stop_flag, max_steps,
        )  # fmt: skip
        if status != NEED_ROOM:
            break
        n_root = ist[IS_N_ROOT]
        cap = 2 * root_t.size
        new_ev = np.empty(cap, dtype=np.int64)
        new_t = np.empty(cap)
        new_y = np.empty((cap, n))
        new_ev[:n_root] = root_ev[:n_root]
        new_t[:n_root] = root_t[:n_root]
        new_y[:n_root] = root_y[:n_root]
        root_ev, root_t, root_y = new_ev, new_t, new_y
    n_out = ist[IS_N_OUT]
    n_root = ist[IS_N_ROOT]
    t_end = st[ST_T] if status != OK else st[ST_T_END]
    return (
        status,
        ist[IS_TERMINAL_EV],
        t_end,
        y_end,
        out_t[:n_out],
        out_y[:n_out],
        root_ev[:n_root],
        root_t[:n_root],
        root_y[:n_root],
        ist[IS_STEPS],
        ist[IS_NFEV],
        st[ST_MAX_C],
        st[ST_MAX_TENSION],
        st[ST_MAX_SPEED],
        ist[IS_NON_FINITE],
    )


def _padded_atol(atol: np.ndarray) -> np.ndarray:
    """atol, padded_width wide: the padding columns get 1 (their scaled errors are then 0 / 1)."""
    out = np.ones(padded_width(atol.size))
    out[: atol.size] = atol
    return out


def integrate_segment(
    model: Model,
    mode: int,
    t0: float,
    y0: np.ndarray,
    t1: float,
    u: np.ndarray,
    output_times: np.ndarray,
    release_enabled: bool | int = True,
    observers: tuple[str, ...] = OBSERVER_NAMES,
    stop_flag: np.ndarray | None = None,
    max_steps: int | None = None,
) -> SegmentResult:
    """Integrate from t0 to t1 (or the first terminal event) in one contact mode.

    Same signature, meaning and results as `_reference.integrate_segment`.
    """
    if stop_flag is None:
        stop_flag = np.zeros(1, dtype=np.int64)
    table = ev.event_table(model, mode, release_enabled, observers)
    kinds = table.kinds
    output_times = np.asarray(output_times, dtype=np.float64)
    appended = not (output_times.size and output_times[-1] == t1)
    t_eval = np.append(output_times, t1) if appended else output_times
    stop_radius = model.stop_radius if model.stop_radius is not None else 0.0
    u = np.asarray(u, dtype=np.float64)
    width = padded_width(model.y0.size)
    (
        status,
        terminal_ev,
        t_end,
        y_end,
        out_t,
        out_y,
        root_ev,
        root_t,
        root_y,
        steps,
        nfev,
        max_c,
        max_tension,
        max_speed,
        non_finite,
    ) = _integrate(
        model.params,
        u,
        int(mode),
        float(t0),
        np.asarray(y0, dtype=np.float64),
        float(t1),
        float(model.rtol),
        _padded_atol(model.atol),
        float(model.max_step),
        t_eval,
        kinds,
        table.directions,
        table.terminal,
        table.first_only,
        table.contact,
        float(stop_radius),
        k.workspace(model.n_tanks),
        np.zeros((N_STAGES_EXTENDED, width)),
        np.zeros((INTERPOLATOR_POWER, width)),
        np.zeros((N_WORK, width)),
        stop_flag,
        model.max_steps if max_steps is None else int(max_steps),
    )
    if status in HALTS:
        return SegmentResult(
            t_end=float(t_end), y_end=y_end, terminal=None, steps=int(steps), rhs_evaluations=int(nfev),
            max_constraint_violation=float(max_c), max_held_tension=float(max_tension),
            max_normal_speed=float(max_speed), halted=HALTS[status],
            non_finite=NON_FINITE_WHAT.get(int(non_finite)),
        )  # fmt: skip
    if status != OK:
        raise RuntimeError(
            f"fast DOP853 failed in [{t0}, {t1}]: required step size is less than spacing between numbers."
        )
    terminal_name = ev.TERMINAL_NAMES[ev.event_base(int(kinds[terminal_ev]))] if terminal_ev >= 0 else None
    terminal_tank = table.tanks[terminal_ev] if terminal_ev >= 0 else None
    tied = [
        table.tanks[j]
        for j in root_ev[table.terminal[root_ev] & (root_ev != terminal_ev)].tolist()
        if table.names[j] == terminal_name and table.tanks[j] is not None
    ]

    # Observer roots in time order, ties in table order (one copy of all their states).
    roots, observed = [], None
    if root_t.size:
        found = np.nonzero(~table.terminal[root_ev] & (root_t > 0.0) & (root_t <= t_end))[0]
        if found.size:
            order = found[np.lexsort((found, root_ev[found], root_t[found]))]
            states = root_y[order]
            names = [table.names[j] for j in root_ev[order].tolist()]
            roots = list(zip(names, root_t[order].tolist(), states, strict=True))
            observed = _observe_all(states, model.params, u, int(mode))

    keep = out_t <= t_end
    if appended and terminal_name is None and keep.size:
        keep[-1] = False
    return SegmentResult(
        t_end=float(t_end),
        y_end=y_end,
        terminal=terminal_name,
        terminal_tank=terminal_tank,
        tied_tanks=tuple(tied),
        roots=roots,
        output_t=out_t[keep],
        output_y=out_y[keep],
        steps=int(steps),
        rhs_evaluations=int(nfev),
        max_constraint_violation=float(max_c),
        max_held_tension=float(max_tension),
        max_normal_speed=float(max_speed),
        root_observables=observed,
    )


@numba.njit(cache=_CACHE, error_model="numpy")
def _observe_all(states, p, u, mode):
    """(d, sdot, d(sdot)/dt) at each root state: the driver's marks, without a Python call per root."""
    out = np.empty((states.shape[0], 3))
    ws = np.zeros((max(int(p[k.P_N_TANKS]), 1), k.WS_COLS))
    for i in range(states.shape[0]):
        d, sdot, sddot, cos_theta = k.separation_observables(states[i], p, u, mode, ws)
        out[i, 0] = d
        out[i, 1] = sdot
        out[i, 2] = sddot
    return out


# --- compiled kernels for the driver's jump rules --------------------------------------
KERNELS = SimpleNamespace(
    surface_value=numba.njit(cache=_CACHE)(k.surface_value),
    release_indicator=numba.njit(cache=_CACHE)(k.release_indicator),
    wall_release=numba.njit(cache=_CACHE)(k.wall_release),
    resting_rebound_speed=numba.njit(cache=_CACHE)(k.resting_rebound_speed),
    normal_velocity_and_mass=numba.njit(cache=_CACHE)(k.normal_velocity_and_mass),
    impact=numba.njit(cache=_CACHE)(k.impact),
    impulse_coupling=numba.njit(cache=_CACHE)(k.impulse_coupling),
    apply_impulse=numba.njit(cache=_CACHE)(k.apply_impulse),
    normal_acceleration=numba.njit(cache=_CACHE)(k.normal_acceleration),
    project_to_wall=numba.njit(cache=_CACHE)(k.project_to_wall),
    place_at_level=numba.njit(cache=_CACHE)(k.place_at_level),
    separation_observables=numba.njit(cache=_CACHE)(k.separation_observables),
)
