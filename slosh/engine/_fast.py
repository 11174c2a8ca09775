"""The fast integrator: scipy's DOP853 and solve_ivp's event handling, compiled by numba.

The physics is not restated here: the right-hand side, the constraint monitor and the
event functions are the `_kernels` functions themselves, compiled into the stepper.
Only the stepping is new, and it follows scipy step for step so that the two engines
take the same steps and agree to round-off:

- `scipy.integrate._ivp.rk.DOP853`: the same coefficient tables, the combined 5th/3rd
  order error norm, the step-size controller (SAFETY 0.9, factors 0.2 .. 10, exponent
  -1/8, no growth right after a rejection), `common.select_initial_step`, and the 7th
  order dense output built from three extra stages (`_dense_output_impl`).
- `scipy.integrate._ivp.ivp.solve_ivp`: events evaluated at every accepted step's end,
  sign changes with direction (`find_active_events`), roots located by Brent's method
  on the dense output with xtol = rtol = 4 eps (`solve_event_equation`, scipy's C
  `brentq`), the earliest terminal root ends the segment and later roots of that step
  are dropped (`handle_events`); output points from the dense output (`t_eval`); the
  segment end is the dense-output value at t1, as `solution.y[:, -1]` is.
- the reference's monitor: accepted steps, the largest |C| and the largest held tension
  at each accepted step's end while on the wall.

Function evaluations are counted as solve_ivp counts them (one at the start, one for
the initial step selection, twelve per attempted step, three per dense output built),
and the step cap (`model.max_step`) is applied as scipy applies it.

The kernels compiled here give bit-identical values to the same kernels run by the
reference in Python. The stepping sums stage combinations in index order where numpy
calls BLAS (another summation order, fused multiply-adds), so the two engines differ
by round-off in each step: the same steps, summaries equal to ~1e-10 in well-posed
runs (tests/engine/test_cross_validation.py).

numba compiles with `cache=True` (see KERNELS_SHA256): `warm_up()` in the package compiles (or loads) every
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

from . import _kernels as k
from ._model import Model
from ._segment import CONTACT, FIRST_ONLY, OBSERVER_NAMES, OBSERVERS, RELEASE, STOP, SegmentResult

# numba keys this module's on-disk cache on this file alone, while the functions here
# compile in the kernels of _kernels.py. So the kernels' digest is recorded here (a test
# keeps it current): updating it changes this file, which invalidates the cache; an edit
# of _kernels.py without it turns the cache off rather than loading stale physics.
KERNELS_SHA256 = "49475cf08ac59eabbce66300f0d97e5e48da6f98cb4ae4bd775e547a2fe53bed"
_CACHE = hashlib.sha256(Path(k.__file__).read_bytes()).hexdigest() == KERNELS_SHA256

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

# Event kinds inside the compiled loop; observer kinds are OBS_BASE + observable index.
EV_CONTACT, EV_RELEASE, EV_STOP, OBS_BASE = 0, 1, 2, 3
TERMINAL_NAMES = {EV_CONTACT: CONTACT, EV_RELEASE: RELEASE, EV_STOP: STOP}

# Segment status codes returned by the compiled loop.
OK, FAILED, NEED_ROOM = 0, -1, 1

# The step loop's carried state between `_march` calls: floats in st, integers in ist
# (IS_Y, IS_Y_OLD, IS_Y_NEW: the rows of the work array that hold y, y_old, y_new).
ST_T, ST_H_ABS, ST_T_END, ST_MAX_C, ST_MAX_TENSION = range(5)
IS_STEPS, IS_NFEV, IS_N_OUT, IS_N_ROOT, IS_T_EVAL_I, IS_TERMINAL_EV, IS_Y, IS_Y_OLD, IS_Y_NEW = range(9)

N = k.N_STATE
# The stepping buffers are NP = 32 wide: the unrolled combinations then run in whole
# SIMD vectors with no scalar remainder. Column 31 stays 0 throughout (f never writes
# it, combinations of zeros are zeros, its atol is 1) and no norm or result reads it.
NP = 32


@intrinsic
def _void_pointer(typingctx, address):
    """The integer `address` as a void pointer (for numba.carray)."""
    sig = types.voidptr(address)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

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
def _norm(x):
    """scipy's RMS norm over the N state components: np.linalg.norm(x) / sqrt(n)."""
    s = 0.0
    for i in range(N):
        s += x[i] * x[i]
    return math.sqrt(s) / math.sqrt(N)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _event_value(kind, y, p, u, mode, stop_radius):
    if kind == EV_CONTACT:
        return k.surface_value(y, p)
    if kind == EV_RELEASE:
        return k.release_indicator(y, p, u)
    if kind == EV_STOP:
        return k.stop_value(y, stop_radius)
    obs = k.separation_observables(y, p, u, mode)
    return obs[kind - OBS_BASE]


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _events_into(kinds, y, p, u, mode, stop_radius, g):
    """All event functions at one state, the observables computed once."""
    have_obs = False
    obs = (0.0, 0.0, 0.0, 0.0)
    for j in range(kinds.size):
        kind = kinds[j]
        if kind >= OBS_BASE:
            if not have_obs:
                obs = k.separation_observables(y, p, u, mode)
                have_obs = True
            g[j] = obs[kind - OBS_BASE]
        else:
            g[j] = _event_value(kind, y, p, u, mode, stop_radius)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _dense_eval(t, t_old, h, y_old, F, out):
    """Dop853DenseOutput._call_impl at one time, into `out`.

    Horner's scheme in x and 1 - x over F[6] .. F[0], as scipy forms it row by row,
    here kept in a register per component.
    """
    x = (t - t_old) / h
    x1 = 1 - x
    for i in range(N):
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
def _brent_fun(t, kind, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius):
    _dense_eval(t, t_old, h, y_old, F, ybuf)
    return _event_value(kind, ybuf, p, u, mode, stop_radius)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _brentq(kind, xa, xb, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius):
    """scipy.optimize.brentq (its C implementation), xtol = rtol = 4 eps, 100 iterations."""
    xtol = BRENT_TOL
    rtol = BRENT_TOL
    xpre = xa
    xcur = xb
    xblk = 0.0
    fblk = 0.0
    spre = 0.0
    scur = 0.0
    fpre = _brent_fun(xpre, kind, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius)
    fcur = _brent_fun(xcur, kind, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius)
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
        fcur = _brent_fun(xcur, kind, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius)
    return xcur


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _combine(K, table, row, n_terms, out):
    """out[i] = sum_j K[j, i] table[row, j], j ascending, as np.dot(K[:n].T, coef[:n]) forms it.

    Zero coefficients are skipped: adding an exact zero leaves every sum unchanged.
    Rows are indexed, never sliced: array views cost reference counting in the loop.
    """
    for i in range(N):
        out[i] = 0.0
    for j in range(n_terms):
        c = table[row, j]
        if c != 0.0:
            for i in range(N):
                out[i] += K[j, i] * c


# --- BEGIN GENERATED (tests/engine/_dop853_source.py) ---


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_1(K, h, y, ytmp):
    """ytmp = y + (K[:1]^T A[1, :1]) h."""
    for i in range(NP):
        a = 0.0
        a += K[0, i] * 0.05260015195876773
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_2(K, h, y, ytmp):
    """ytmp = y + (K[:2]^T A[2, :2]) h."""
    for i in range(NP):
        a = 0.0
        a += K[0, i] * 0.0197250569845379
        a += K[1, i] * 0.0591751709536137
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_3(K, h, y, ytmp):
    """ytmp = y + (K[:3]^T A[3, :3]) h."""
    for i in range(NP):
        a = 0.0
        a += K[0, i] * 0.02958758547680685
        a += K[2, i] * 0.08876275643042054
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_4(K, h, y, ytmp):
    """ytmp = y + (K[:4]^T A[4, :4]) h."""
    for i in range(NP):
        a = 0.0
        a += K[0, i] * 0.2413651341592667
        a += K[2, i] * -0.8845494793282861
        a += K[3, i] * 0.924834003261792
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_5(K, h, y, ytmp):
    """ytmp = y + (K[:5]^T A[5, :5]) h."""
    for i in range(NP):
        a = 0.0
        a += K[0, i] * 0.037037037037037035
        a += K[3, i] * 0.17082860872947386
        a += K[4, i] * 0.12546768756682242
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_6(K, h, y, ytmp):
    """ytmp = y + (K[:6]^T A[6, :6]) h."""
    for i in range(NP):
        a = 0.0
        a += K[0, i] * 0.037109375
        a += K[3, i] * 0.17025221101954405
        a += K[4, i] * 0.06021653898045596
        a += K[5, i] * -0.017578125
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_7(K, h, y, ytmp):
    """ytmp = y + (K[:7]^T A[7, :7]) h."""
    for i in range(NP):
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
    for i in range(NP):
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
    for i in range(NP):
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
    for i in range(NP):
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
    for i in range(NP):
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
def _stage_state_12(K, h, y, ytmp):
    """ytmp = y + (K[:12]^T A[12, :12]) h."""
    for i in range(NP):
        a = 0.0
        a += K[0, i] * 0.054293734116568765
        a += K[5, i] * 4.450312892752409
        a += K[6, i] * 1.8915178993145003
        a += K[7, i] * -5.801203960010585
        a += K[8, i] * 0.3111643669578199
        a += K[9, i] * -0.1521609496625161
        a += K[10, i] * 0.20136540080403034
        a += K[11, i] * 0.04471061572777259
        ytmp[i] = y[i] + a * h


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _stage_state_13(K, h, y, ytmp):
    """ytmp = y + (K[:13]^T A[13, :13]) h."""
    for i in range(NP):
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
    for i in range(NP):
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
    for i in range(NP):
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
def _rk_stages(K, h, y, ytmp, p, u, mode):
    """Stages 1 .. 11 of rk_step into K (K[0] = f(y) already there)."""
    _stage_state_1(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[1])
    _stage_state_2(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[2])
    _stage_state_3(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[3])
    _stage_state_4(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[4])
    _stage_state_5(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[5])
    _stage_state_6(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[6])
    _stage_state_7(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[7])
    _stage_state_8(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[8])
    _stage_state_9(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[9])
    _stage_state_10(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[10])
    _stage_state_11(K, h, y, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[11])


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _dense_stages(K, h, y_old, ytmp, p, u, mode):
    """The dense output's extra stages 13 .. 15 into K."""
    _stage_state_13(K, h, y_old, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[13])
    _stage_state_14(K, h, y_old, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[14])
    _stage_state_15(K, h, y_old, ytmp)
    k.rhs_into_and_wall(ytmp, p, u, mode, K[15])


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _rk_solution(K, h, y, y_new):
    """y_new = y + h K[:12]^T B."""
    for i in range(NP):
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
def _rk_error_sums(K, y, y_new, atol, rtol, e5, e3):
    """sum (err5 / scale)^2 and sum (err3 / scale)^2 of _estimate_error_norm, i ascending.

    The scaled errors first, all NP columns into e5 and e3 (a loop the compiler
    vectorizes), then the two sums over the N state components in index order."""
    for i in range(NP):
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
    for i in range(N):
        s5 += e5[i] * e5[i]
        s3 += e3[i] * e3[i]
    return s5, s3


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _dense_rows(K, h, F):
    """F[3 + r] = h K^T D[r], r = 0 .. 3."""
    for i in range(NP):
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


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _dense_table(K, h, y, y_old, f, ytmp, F, p, u, mode):
    """Dop853._dense_output_impl: three extra stages, then the interpolant's F table."""
    _dense_stages(K, h, y_old, ytmp, p, u, mode)
    for i in range(N):
        dyi = y[i] - y_old[i]
        F[0, i] = dyi
        F[1, i] = h * K[0, i] - dyi
        F[2, i] = 2 * dyi - h * (f[i] + K[0, i])
    _dense_rows(K, h, F)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _events_at_step_end(kinds, y, p, mode, stop_radius, g, a_bm, lam, c_ddot_free, g_norm):
    """`_events_into` at an accepted step's end, from the derivative's own evaluation there.

    (a_bm, lam, c_ddot_free, |G|) are what `rhs_into_and_wall` returned for the step's
    last stage, at this very y, in this mode: the release indicator and the observables
    are the same expressions of them as `release_indicator` and `separation_observables`
    form from their own `accelerations` call (test_fast_kernels checks it bit for bit).
    """
    have_obs = False
    obs = (0.0, 0.0, 0.0, 0.0)
    for j in range(kinds.size):
        kind = kinds[j]
        if kind >= OBS_BASE:
            if not have_obs:
                obs = k.observables_from(y, p, a_bm)
                have_obs = True
            g[j] = obs[kind - OBS_BASE]
        elif kind == EV_CONTACT:
            g[j] = k.surface_value(y, p)
        elif kind == EV_RELEASE:
            g[j] = min(g_norm * lam - p[k.P_FADH], -c_ddot_free)
        else:
            g[j] = k.stop_value(y, stop_radius)


@numba.njit(cache=_CACHE, error_model="numpy", _nrt=False)
def _march(
    p,
    u,
    mode,
    t1,
    rtol,
    atol,
    max_step,
    t_eval,
    kinds,
    directions,
    terminal,
    first_only,
    stop_radius,
    wall,
    K,
    F,
    W,
    g,
    g_new,
    active,
    act_t,
    order_buf,
    watching,
    out_t,
    out_y,
    root_ev,
    root_t,
    root_y,
    y_end,
    st,
    ist,
):
    """The step loop of `_integrate`, on arrays it allocated: no reference counting inside.

    Runs until the segment ends (OK), a terminal event (OK, ist[TERMINAL_EV] >= 0), a
    failure (FAILED), or until the root arrays might not hold one more step's roots
    (NEED_ROOM: the caller grows them and calls again). Everything the loop carries
    from step to step lives in st, ist, W, K, g and watching, so a call resumes exactly
    where the last one stopped.
    """
    n_ev = kinds.size
    n_eval = t_eval.size
    t = st[ST_T]
    h_abs = st[ST_H_ABS]
    t_end = st[ST_T_END]
    max_c = st[ST_MAX_C]
    max_tension = st[ST_MAX_TENSION]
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
    a_bm_new, lam_new, c_ddot_new, c_new, g_norm_new = (0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0
    finished = False
    status = OK
    while True:
        if n_root + n_ev > root_t.size:  # a step records at most n_ev roots
            status = NEED_ROOM
            break
        # --- RungeKutta._step_impl ---------------------------------------------------
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        if h_abs > max_step:
            h_abs = max_step
        elif h_abs < min_step:
            h_abs = min_step
        rejected = False
        t_new = t
        h = 0.0
        while True:
            if h_abs < min_step:
                for i in range(N):
                    y_end[i] = y[i]
                status = FAILED
                break
            h = h_abs
            t_new = t + h
            if t_new - t1 > 0:
                t_new = t1
            h = t_new - t
            h_abs = abs(h)
            # rk_step
            for i in range(N):
                K[0, i] = f[i]
            _rk_stages(K, h, y, ytmp, p, u, mode)
            _rk_solution(K, h, y, y_new)
            # f(y_new) into K[12]; what it found at y_new serves the step-end checks
            a_bm_new, lam_new, c_ddot_new, c_new, g_norm_new = k.rhs_into_and_wall(
                y_new, p, u, mode, K[N_STAGES]
            )
            nfev += N_STAGES
            # DOP853._estimate_error_norm
            s5, s3 = _rk_error_sums(K, y, y_new, atol, rtol, err5, err3)
            err5_norm_2 = math.sqrt(s5) ** 2
            err3_norm_2 = math.sqrt(s3) ** 2
            if err5_norm_2 == 0 and err3_norm_2 == 0:
                error_norm = 0.0
            else:
                denom = err5_norm_2 + 0.01 * err3_norm_2
                error_norm = abs(h) * err5_norm_2 / math.sqrt(denom * N)
            if error_norm < 1:
                if error_norm == 0:
                    factor = MAX_FACTOR
                else:
                    factor = min(MAX_FACTOR, SAFETY * error_norm**ERROR_EXPONENT)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            h_abs *= max(MIN_FACTOR, SAFETY * error_norm**ERROR_EXPONENT)
            rejected = True
        if status == FAILED:
            break
        t_old = t
        # y_old <- y <- y_new by passing the three buffers round, no copies
        y_old, y, y_new = y, y_new, y_old
        iy, iold, inew = inew, iy, iold
        for i in range(N):
            f[i] = K[N_STAGES, i]
        t = t_new
        if t - t1 >= 0:
            finished = True

        # --- the reference's monitor, at the accepted step's end ---------------------
        steps += 1
        if wall:
            # |C| and wall_release(y), as accelerations_and_wall formed them at this y
            c_abs = abs(c_new)
            if c_abs > max_c:
                max_c = c_abs
            excess = g_norm_new * lam_new - p[k.P_FADH]
            c_ddot_free = c_ddot_new
            if excess > 0.0 and c_ddot_free >= 0.0:
                held = excess + p[k.P_FADH]
                if held > max_tension:
                    max_tension = held

        dense = False
        # --- events (find_active_events, handle_events) -------------------------------
        t_stop = t
        terminate = False
        if n_ev > 0:
            _events_at_step_end(
                kinds, y, p, mode, stop_radius, g_new, a_bm_new, lam_new, c_ddot_new, g_norm_new
            )
            n_act = 0
            for j in range(n_ev):
                if not watching[j]:
                    continue
                up = g[j] <= 0 and g_new[j] >= 0
                down = g[j] >= 0 and g_new[j] <= 0
                if (
                    (up and directions[j] > 0)
                    or (down and directions[j] < 0)
                    or ((up or down) and directions[j] == 0)
                ):
                    active[n_act] = j
                    n_act += 1
            if n_act > 0:
                _dense_table(K, h, y, y_old, f, ytmp, F, p, u, mode)
                nfev += N_STAGES_EXTENDED - N_STAGES - 1
                dense = True
                for a in range(n_act):
                    act_t[a] = _brentq(
                        kinds[active[a]], t_old, t, t_old, h, y_old, F, ybuf, p, u, mode, stop_radius
                    )
                n_keep = n_act
                any_terminal = False
                for a in range(n_act):
                    if terminal[active[a]]:
                        any_terminal = True
                if any_terminal:
                    # np.argsort of a handful of roots: insertion sort, stable
                    for a in range(n_act):
                        order_buf[a] = a
                    for a in range(1, n_act):
                        key = order_buf[a]
                        b = a - 1
                        while b >= 0 and act_t[order_buf[b]] > act_t[key]:
                            order_buf[b + 1] = order_buf[b]
                            b -= 1
                        order_buf[b + 1] = key
                    for a in range(n_act):
                        if terminal[active[order_buf[a]]]:
                            n_keep = a + 1
                            break
                    terminate = True
                else:
                    for a in range(n_act):
                        order_buf[a] = a
                for a in range(n_keep):
                    j = active[order_buf[a]]
                    root_ev[n_root] = j
                    root_t[n_root] = act_t[order_buf[a]]
                    if first_only[j] and root_t[n_root] > 0.0:
                        watching[j] = False
                    _dense_eval(root_t[n_root], t_old, h, y_old, F, root_y[n_root])
                    n_root += 1
                if terminate:
                    j_last = active[order_buf[n_keep - 1]]
                    terminal_ev = j_last
                    t_stop = act_t[order_buf[n_keep - 1]]
                    t_end = t_stop
                    _dense_eval(t_stop, t_old, h, y_old, F, y_end)
            for j in range(n_ev):
                g[j] = g_new[j]

        # --- t_eval points up to t_stop (searchsorted side="right") -------------------
        i_new = t_eval_i
        while i_new < n_eval and t_eval[i_new] <= t_stop:
            i_new += 1
        if i_new > t_eval_i:
            if not dense:
                _dense_table(K, h, y, y_old, f, ytmp, F, p, u, mode)
                nfev += N_STAGES_EXTENDED - N_STAGES - 1
                dense = True
            for q in range(t_eval_i, i_new):
                out_t[n_out] = t_eval[q]
                _dense_eval(t_eval[q], t_old, h, y_old, F, out_y[n_out])
                n_out += 1
            t_eval_i = i_new

        if terminate:
            break
        if finished:
            if n_out > 0:
                for i in range(N):
                    y_end[i] = out_y[n_out - 1, i]
            else:
                for i in range(N):
                    y_end[i] = y[i]
            break

    st[ST_T] = t
    st[ST_H_ABS] = h_abs
    st[ST_T_END] = t_end
    st[ST_MAX_C] = max_c
    st[ST_MAX_TENSION] = max_tension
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


@numba.njit(cache=_CACHE, error_model="numpy")
def _integrate(
    p,
    u,
    mode,
    t0,
    y0,
    t1,
    rtol,
    atol,
    max_step,
    t_eval,
    kinds,
    directions,
    terminal,
    first_only,
    stop_radius,
    wall,
    K,
    F,
    work,
):
    """One segment, as solve_ivp(method="DOP853", t_eval=..., events=...) integrates it.

    An event flagged `first_only` is no longer watched once a root of it at t > 0 is
    recorded (FIRST_ONLY observers; it never changes the steps).

    K (16 x NP), F (7 x NP) and work (12 x NP), zeroed, are scratch arrays the caller owns (and so
    keeps alive). This shell allocates and takes the first evaluations; the step loop
    (`_march`) works on reference-count-free views of them and of p, u.
    """
    n_ev = kinds.size
    p = _raw(p)
    u = _raw(u)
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
    for i in range(N):
        y[i] = y0[i]
        y_old[i] = y0[i]
    g = np.empty(n_ev)
    g_new = np.empty(n_ev)
    n_eval = t_eval.size
    out_t = np.empty(n_eval)
    out_y = np.empty((n_eval, N))
    n_out = 0
    cap = 16
    root_ev = np.empty(cap, dtype=np.int64)
    root_t = np.empty(cap)
    root_y = np.empty((cap, N))
    n_root = 0
    active = np.empty(n_ev, dtype=np.int64)
    watching = np.ones(n_ev, dtype=np.bool_)
    act_t = np.empty(n_ev)
    order_buf = np.empty(n_ev, dtype=np.int64)

    steps = 0
    max_c = 0.0
    max_tension = 0.0
    terminal_ev = -1
    t_end = t1
    y_end = y0.copy()

    k.rhs_into_and_wall(y, p, u, mode, f)
    nfev = 1
    t = t0
    if t1 == t0:
        return OK, -1, t0, y_end, out_t[:0], out_y[:0], root_ev[:0], root_t[:0], root_y[:0], 0, nfev, 0.0, 0.0

    # --- select_initial_step ---------------------------------------------------------
    interval = abs(t1 - t0)
    for i in range(N):
        scale[i] = atol[i] + abs(y[i]) * rtol
    for i in range(N):
        ytmp[i] = y[i] / scale[i]
    d0 = _norm(ytmp)
    for i in range(N):
        ytmp[i] = f[i] / scale[i]
    d1 = _norm(ytmp)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    h0 = min(h0, interval)
    for i in range(N):
        ytmp[i] = y[i] + h0 * f[i]
    k.rhs_into_and_wall(ytmp, p, u, mode, ybuf)
    nfev += 1
    for i in range(N):
        ytmp[i] = (ybuf[i] - f[i]) / scale[i]
    d2 = _norm(ytmp) / h0
    h1 = max(1e-6, h0 * 1e-3) if d1 <= 1e-15 and d2 <= 1e-15 else (0.01 / max(d1, d2)) ** (1 / (7 + 1))
    h_abs = min(100 * h0, h1, interval, max_step)

    _events_into(kinds, y, p, u, mode, stop_radius, g)
    st = np.array([t, h_abs, t_end, max_c, max_tension])
    ist = np.array([steps, nfev, n_out, n_root, 0, terminal_ev, 2, 3, 4], dtype=np.int64)
    while True:
        status = _march(
            p,
            u,
            mode,
            t1,
            rtol,
            atol,
            max_step,
            t_eval,
            kinds,
            directions,
            terminal,
            first_only,
            stop_radius,
            wall,
            K,
            F,
            W,
            g,
            g_new,
            active,
            act_t,
            order_buf,
            watching,
            out_t,
            out_y,
            root_ev,
            root_t,
            root_y,
            y_end,
            st,
            ist,
        )
        if status != NEED_ROOM:
            break
        n_root = ist[IS_N_ROOT]
        cap = 2 * root_t.size
        new_ev = np.empty(cap, dtype=np.int64)
        new_t = np.empty(cap)
        new_y = np.empty((cap, N))
        new_ev[:n_root] = root_ev[:n_root]
        new_t[:n_root] = root_t[:n_root]
        new_y[:n_root] = root_y[:n_root]
        root_ev, root_t, root_y = new_ev, new_t, new_y
    n_out = ist[IS_N_OUT]
    n_root = ist[IS_N_ROOT]
    t_end = st[ST_T] if status == FAILED else st[ST_T_END]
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
    )


_EVENT_TABLES: dict = {}


def _event_table(model: Model, mode: int, release_enabled: bool, observers: tuple[str, ...]):
    """(kinds, directions, terminal, first_only, names) of the segment's events, in the reference's order."""
    key = (model.has_particle, model.stop_radius is not None, mode, release_enabled, observers)
    table = _EVENT_TABLES.get(key)
    if table is None:
        kinds, directions, terminal, names = [], [], [], []
        if model.has_particle and mode == k.MODE_FREE:
            kinds.append(EV_CONTACT)
            directions.append(1.0)
            terminal.append(True)
            names.append(CONTACT)
        if model.has_particle and mode == k.MODE_WALL and release_enabled:
            kinds.append(EV_RELEASE)
            directions.append(1.0)
            terminal.append(True)
            names.append(RELEASE)
        if model.stop_radius is not None:
            kinds.append(EV_STOP)
            directions.append(-1.0)
            terminal.append(True)
            names.append(STOP)
        for name, index, direction in OBSERVERS:
            if name in observers:
                kinds.append(OBS_BASE + index)
                directions.append(direction)
                terminal.append(False)
                names.append(name)
        table = (
            np.array(kinds, dtype=np.int64),
            np.array(directions, dtype=np.float64),
            np.array(terminal, dtype=np.bool_),
            np.array([name in FIRST_ONLY for name in names], dtype=np.bool_),
            tuple(names),
        )
        _EVENT_TABLES[key] = table
    return table


def _padded_atol(atol: np.ndarray) -> np.ndarray:
    """atol, NP wide: the padding column gets 1 (its scaled errors are then 0 / 1)."""
    out = np.ones(NP)
    out[:N] = atol
    return out


def integrate_segment(
    model: Model,
    mode: int,
    t0: float,
    y0: np.ndarray,
    t1: float,
    u: np.ndarray,
    output_times: np.ndarray,
    release_enabled: bool = True,
    observers: tuple[str, ...] = OBSERVER_NAMES,
) -> SegmentResult:
    """Integrate from t0 to t1 (or the first terminal event) in one contact mode.

    Same signature and meaning as `_reference.integrate_segment`, except that a
    FIRST_ONLY observer reports only its first root.
    """
    kinds, directions, terminal, first_only, names = _event_table(model, mode, release_enabled, observers)
    output_times = np.asarray(output_times, dtype=np.float64)
    appended = not (output_times.size and output_times[-1] == t1)
    t_eval = np.append(output_times, t1) if appended else output_times
    stop_radius = model.stop_radius if model.stop_radius is not None else 0.0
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
    ) = _integrate(
        model.params,
        np.asarray(u, dtype=np.float64),
        int(mode),
        float(t0),
        np.asarray(y0, dtype=np.float64),
        float(t1),
        float(model.rtol),
        _padded_atol(model.atol),
        float(getattr(model, "max_step", None) or np.inf),
        t_eval,
        kinds,
        directions,
        terminal,
        first_only,
        float(stop_radius),
        bool(mode == k.MODE_WALL),
        np.zeros((N_STAGES_EXTENDED, NP)),
        np.zeros((INTERPOLATOR_POWER, NP)),
        np.zeros((12, NP)),
    )
    if status != OK:
        raise RuntimeError(
            f"fast DOP853 failed in [{t0}, {t1}]: required step size is less than spacing between numbers."
        )

    name_of_terminal = None
    if terminal_ev >= 0:
        name_of_terminal = TERMINAL_NAMES[int(kinds[terminal_ev])]

    # Observer roots, grouped by observer as the reference collects them, then in time order:
    # sorted by time, ties by observer, then by the order found (one copy of all their states).
    roots, observed = [], None
    if root_t.size:
        offset = root_ev - int(np.count_nonzero(terminal))
        found = np.nonzero((offset >= 0) & (offset < len(OBSERVERS)) & (root_t > 0.0) & (root_t <= t_end))[0]
        if found.size:
            order = found[np.lexsort((found, offset[found], root_t[found]))]
            states = root_y[order]
            roots = list(
                zip([names[j] for j in root_ev[order].tolist()], root_t[order].tolist(), states, strict=True)
            )
            observed = _observe_all(states, model.params, np.asarray(u, dtype=np.float64), int(mode))

    keep = out_t <= t_end
    if appended and name_of_terminal is None and keep.size:
        keep[-1] = False
    return SegmentResult(
        t_end=float(t_end),
        y_end=y_end,
        terminal=name_of_terminal,
        roots=roots,
        output_t=out_t[keep],
        output_y=out_y[keep],
        steps=int(steps),
        rhs_evaluations=int(nfev),
        max_constraint_violation=float(max_c),
        max_held_tension=float(max_tension),
        root_observables=observed,
    )


@numba.njit(cache=_CACHE, error_model="numpy")
def _observe_all(states, p, u, mode):
    """(d, sdot, d(sdot)/dt) at each root state: the driver's marks, without a Python call per root."""
    out = np.empty((states.shape[0], 3))
    for i in range(states.shape[0]):
        d, sdot, sddot, cos_theta = k.separation_observables(states[i], p, u, mode)
        out[i, 0] = d
        out[i, 1] = sdot
        out[i, 2] = sddot
    return out


# --- compiled kernels for the driver's jump rules --------------------------------------
KERNELS = SimpleNamespace(
    surface_value=numba.njit(cache=_CACHE)(k.surface_value),
    release_indicator=numba.njit(cache=_CACHE)(k.release_indicator),
    normal_velocity_and_mass=numba.njit(cache=_CACHE)(k.normal_velocity_and_mass),
    impact=numba.njit(cache=_CACHE)(k.impact),
    project_to_wall=numba.njit(cache=_CACHE)(k.project_to_wall),
    place_at_level=numba.njit(cache=_CACHE)(k.place_at_level),
    separation_observables=numba.njit(cache=_CACHE)(k.separation_observables),
)
