"""The physics, as plain functions on flat float arrays (docs/model.md has the equations).

Nothing here knows about Python objects, dicts or pydantic: every function takes the
state vector `y`, the parameter vector `p` and the thruster controls `u` as float64
arrays, so that the reference engine calls them as they are and a compiled fast path
can compile the very same functions (they are marked `register_jitable`, which leaves
them ordinary Python functions when called from Python). 3-vectors inside are tuples
of floats, which a compiler keeps in registers: the inner loop allocates nothing but
the derivative it returns.

State layout (SI, inertial components unless noted), positions relative to the
command module's orbit so that the few-metre tank geometry keeps its precision while
the vehicle is 6000 km from Earth's centre:

    y[0:3]   r_m     CM inertial position (absolute)
    y[3:6]   v_m     CM inertial velocity
    y[6:9]   r_bm    bus centre of mass relative to the CM
    y[9:12]  v_bm    its velocity
    y[12:15] omega   bus angular velocity, body axes
    y[15:24] C_bi    DCM inertial -> body, row-major (rows: body axes in F_i)
    y[24:27] rho_i   particle relative to the bus centre of mass, r_p - r_b
    y[27:30] w_i     particle velocity relative to the bus centre of mass, v_p - v_b
    y[30]    E_f     energy dissipated by friction so far
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is the fast path's compiler; without it these stay plain Python functions.
    from numba.extending import register_jitable

    def jitable(function):
        """Compiled where a compiled function calls it, without reference counting.

        Nothing here allocates but `rhs` (and the caller keeps every array alive), so the
        compiled kernels skip numba's runtime: no reference-count calls per array use.
        """
        return register_jitable(_nrt=False)(function)

    def inlined(function):
        """`jitable`, and inlined into its callers by numba, not called.

        Each compiled call passes its arrays by value; the few large kernels the
        right-hand side is made of are inlined, so that none of that happens inside an
        evaluation and LLVM optimizes across them.
        """
        return register_jitable(_nrt=False, inline="always")(function)

    allocating = register_jitable

except ImportError:  # pragma: no cover - exercised only where numba is absent

    def jitable(function):
        return function

    inlined = allocating = jitable


# --- state layout -----------------------------------------------------------------
N_STATE = 31
R_M, V_M, R_BM, V_BM, OMEGA, DCM, RHO, W_REL, E_FRICTION = 0, 3, 6, 9, 12, 15, 24, 27, 30

# --- parameter layout -------------------------------------------------------------
P_MB, P_MP = 0, 1
P_J, P_JINV = 2, 11  # 9 each, row-major
P_RCB = 20  # 3
P_CTB = 23  # 9, row-major (the histories' tank-axes position; the kernels use P_Q)
P_W = 32  # 3: 1/a1^2, 1/a2^2, 1/a2^2 (W's diagonal; the kernels use P_Q)
P_CF, P_E, P_FADH, P_MU = 35, 36, 37, 38
P_BAUMGARTE = 39  # constraint-stabilization rate, 1/s
P_HAS_PARTICLE = 40
P_XB0 = 41  # 3: body x axis at t = 0, inertial components
P_INV_MB, P_INV_MASS = 44, 45  # 1/m_B and 1/m_P + 1/m_B, so that the inner loop multiplies
P_Q = 46  # 9, row-major: Q = C_tb^T W C_tb, the ellipsoid's matrix in body axes
P_GRAZE_MIN = 55  # the least C at a maximum of C between two nodes that makes a graze a contact
N_PARAM = 56

# --- controls: piecewise-constant thruster force and torque, body axes ------------
U_FORCE, U_TORQUE = 0, 3
N_CONTROL = 6

MODE_FREE, MODE_WALL = 0, 1


# --- small linear algebra on 3-tuples and row-major 3x3 blocks of flat arrays --------
@jitable
def vec(a, offset):
    """The 3-vector a[offset : offset + 3] as a tuple."""
    return (a[offset], a[offset + 1], a[offset + 2])


@jitable
def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@jitable
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@jitable
def scale(a, c):
    return (a[0] * c, a[1] * c, a[2] * c)


@jitable
def axpy(c, a, b):
    """c a + b."""
    return (c * a[0] + b[0], c * a[1] + b[1], c * a[2] + b[2])


@jitable
def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@jitable
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@jitable
def mat_vec(m, offset, v):
    """(M v) for the 3x3 row-major block of `m` starting at `offset`."""
    return (
        m[offset] * v[0] + m[offset + 1] * v[1] + m[offset + 2] * v[2],
        m[offset + 3] * v[0] + m[offset + 4] * v[1] + m[offset + 5] * v[2],
        m[offset + 6] * v[0] + m[offset + 7] * v[1] + m[offset + 8] * v[2],
    )


@jitable
def mat_t_vec(m, offset, v):
    """(M^T v) for the 3x3 row-major block of `m` starting at `offset`."""
    return (
        m[offset] * v[0] + m[offset + 3] * v[1] + m[offset + 6] * v[2],
        m[offset + 1] * v[0] + m[offset + 4] * v[1] + m[offset + 7] * v[2],
        m[offset + 2] * v[0] + m[offset + 5] * v[1] + m[offset + 8] * v[2],
    )


# --- gravity ----------------------------------------------------------------------
@inlined
def radius_terms(r):
    """(|r|^2, |r|, 1/|r|^3): what point-mass gravity at r needs, one sqrt and one division."""
    r2 = dot(r, r)
    rn = math.sqrt(r2)
    return r2, rn, 1.0 / (r2 * rn)


@jitable
def gravity(mu, r):
    """Point-mass gravity -mu r / |r|^3 (zero when mu = 0)."""
    if mu == 0.0:
        return (0.0, 0.0, 0.0)
    return scale(r, -mu * radius_terms(r)[2])


@inlined
def gravity_step(mu, r_ref, ref_terms, d):
    """(g(r_ref + d) - g(r_ref), radius_terms(r_ref + d)), free of cancellation.

    With r = r_ref + d, a = |r_ref|, b = |r|: g(r) - g(r_ref) = -mu (d / b^3 +
    (1/b^3 - 1/a^3) r_ref), and 1/b^3 - 1/a^3 = -(b^2 - a^2)(a^2 + ab + b^2) / ((a + b) a^3 b^3)
    is formed from b^2 - a^2 = d . (2 r_ref + d), which is small and exact to round-off.
    `ref_terms` = radius_terms(r_ref), so that a chain of points shares its radii.
    """
    a2, a, inv_a3 = ref_terms
    b_terms = radius_terms(add(r_ref, d))
    b2, b, inv_b3 = b_terms
    diff_sq = dot(d, axpy(2.0, r_ref, d))
    inv_diff = -diff_sq * (a2 + a * b + b2) * inv_a3 * inv_b3 / (a + b)
    return scale(axpy(inv_diff, r_ref, scale(d, inv_b3)), -mu), b_terms


@jitable
def gravity_difference(mu, r_ref, d):
    """g(r_ref + d) - g(r_ref), free of the cancellation of subtracting two big vectors."""
    if mu == 0.0:
        return (0.0, 0.0, 0.0)
    return gravity_step(mu, r_ref, radius_terms(r_ref), d)[0]


@inlined
def gravity_field(mu, r_m, r_bm, rho):
    """(g(r_m), g(r_b) - g(r_m), g(r_p) - g(r_b)) for r_b = r_m + r_bm, r_p = r_b + rho.

    The CM's gravity and the two differences the bus and the particle feel, the three
    radii computed once each (gravity and gravity_difference give the same values).
    """
    if mu == 0.0:
        zero = (0.0, 0.0, 0.0)
        return zero, zero, zero
    m_terms = radius_terms(r_m)
    dg_b, b_terms = gravity_step(mu, r_m, m_terms, r_bm)
    dg_p, _ = gravity_step(mu, add(r_m, r_bm), b_terms, rho)
    return scale(r_m, -mu * m_terms[2]), dg_b, dg_p


# --- geometry of the particle in the tank -------------------------------------------
@inlined
def tank_geometry(y, p):
    """Particle position rho_b, its rate rhod_b, and c = rho_b - r_cb (all body axes).

    rhod_b = C_bi w_i - omega x rho_b is the particle's velocity relative to the wall
    material; c is the particle relative to the tank centre. The tank-axes position of
    model.md is s = C_tb c; the kernels work with c and Q = C_tb^T W C_tb instead, so
    that s^T W s = c^T Q c and the tank rotation never enters the inner loop.
    """
    rho_b = mat_vec(y, DCM, vec(y, RHO))
    rhod_b = sub(mat_vec(y, DCM, vec(y, W_REL)), cross(vec(y, OMEGA), rho_b))
    return rho_b, rhod_b, sub(rho_b, vec(p, P_RCB))


@jitable
def constraint_value(c, p):
    """C = c^T Q c - 1 (= s^T W s - 1): negative inside the ellipsoid, zero on the wall."""
    return dot(c, mat_vec(p, P_Q, c)) - 1.0


@jitable
def constraint_gradient(c, p):
    """G = 2 Q c (= C_tb^T 2 W s): the outward normal in body axes, not unit."""
    return scale(mat_vec(p, P_Q, c), 2.0)


@jitable
def lambda_dot_nu(y, p, rho_b, rhod_b, G):
    """(dLambda/dt) nu = 2 rhod_b^T Q rhod_b + G^T (-2 omega x rhod_b - omega x (omega x rho_b)).

    (model.md's 2 sd^T W sd + g^T C_tb (...), with sd = C_tb rhod_b and G = C_tb^T g.)
    """
    om = vec(y, OMEGA)
    acc = axpy(-2.0, cross(om, rhod_b), scale(cross(om, cross(om, rho_b)), -1.0))
    return 2.0 * dot(rhod_b, mat_vec(p, P_Q, rhod_b)) + dot(G, acc)


@jitable
def constraint_jacobian(y, p, rho_b, G):
    """The blocks of Lambda: (-n_i, Lambda_omega, n_i) with n_i = C_bi^T G, G the body normal.

    Returns n_i (inertial) and Lambda_omega = G x rho_b, the angular block written as a
    column (so Lambda nu = -n_i.v_b + Lambda_omega.omega + n_i.v_p).
    """
    return mat_t_vec(y, DCM, G), cross(G, rho_b)


# --- dynamics -----------------------------------------------------------------------
@jitable
def accelerations(y, p, u, mode, friction_on):
    """Bus and particle accelerations in the given contact mode.

    Returns (a_bm, omega_dot, a_rel, lam, friction_power, c_ddot_free) where a_bm is
    the bus acceleration relative to the CM, a_rel = dv_p/dt - dv_b/dt, lam the
    constraint multiplier (0 when free), friction_power = C_f |u|^2 >= 0 and
    c_ddot_free the constraint's second derivative if the particle were released
    (no constraint force, no friction); the separation test uses its sign.
    """
    a_bm, omega_dot, a_rel, lam, power, c_ddot_free, c_val, g_norm, g_m = accelerations_and_wall(
        y, p, u, mode, friction_on
    )
    return a_bm, omega_dot, a_rel, lam, power, c_ddot_free


@inlined
def accelerations_and_wall(y, p, u, mode, friction_on):
    """`accelerations`, plus (C, |G|) of the wall geometry it formed on the way, and g(r_m).

    C = constraint_value(c) and |G| = |constraint_gradient(c)| at y, the very values
    that `tank_geometry` and the constraint functions give there; (0, 0) where no wall
    geometry is formed (no particle, or free flight). g(r_m) is the CM's own gravity,
    from the radii the differences share. One evaluation then serves the derivative,
    the monitor and the release indicator at a step's end.
    """
    inv_mb = p[P_INV_MB]
    om = vec(y, OMEGA)
    torque = sub(vec(u, U_TORQUE), cross(om, mat_vec(p, P_J, om)))
    thrust_i = mat_t_vec(y, DCM, vec(u, U_FORCE))
    g_m, dg_b, dg_p = gravity_field(p[P_MU], vec(y, R_M), vec(y, R_BM), vec(y, RHO))
    a_bm = axpy(inv_mb, thrust_i, dg_b)
    omega_dot = mat_vec(p, P_JINV, torque)
    if p[P_HAS_PARTICLE] == 0.0:
        return a_bm, omega_dot, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0, 0.0, g_m

    a_rel = axpy(-inv_mb, thrust_i, dg_p)
    if mode == MODE_FREE:
        return a_bm, omega_dot, a_rel, 0.0, 0.0, 0.0, 0.0, 0.0, g_m

    rho_b, rhod_b, c = tank_geometry(y, p)
    G = constraint_gradient(c, p)
    n_i, lam_w = constraint_jacobian(y, p, rho_b, G)
    ldn = lambda_dot_nu(y, p, rho_b, rhod_b, G)
    c_ddot_free = dot(n_i, a_rel) + dot(lam_w, omega_dot) + ldn
    inv_mass = p[P_INV_MASS]

    g_norm = math.sqrt(dot(G, G))
    power = 0.0
    if friction_on and p[P_CF] > 0.0:
        # Viscous friction on the velocity relative to the wall material, its normal part
        # (round-off while on the wall) projected out; internal to bus + particle.
        nb = scale(G, 1.0 / g_norm)
        slip = axpy(-dot(rhod_b, nb), nb, rhod_b)
        power = p[P_CF] * dot(slip, slip)
        f_b = scale(slip, p[P_CF])
        f_i = mat_t_vec(y, DCM, f_b)
        a_bm = axpy(inv_mb, f_i, a_bm)
        a_rel = axpy(-inv_mass, f_i, a_rel)
        omega_dot = add(omega_dot, mat_vec(p, P_JINV, cross(rho_b, f_b)))

    k_rate = p[P_BAUMGARTE]
    c_val = constraint_value(c, p)
    c_dot = dot(G, rhod_b)
    jinv_lw = mat_vec(p, P_JINV, lam_w)
    denom = dot(n_i, n_i) * inv_mass + dot(lam_w, jinv_lw)
    stabilization = 2.0 * k_rate * c_dot + k_rate * k_rate * c_val
    lam = -(dot(n_i, a_rel) + dot(lam_w, omega_dot) + ldn + stabilization) / denom
    a_bm = axpy(-lam * inv_mb, n_i, a_bm)
    omega_dot = axpy(lam, jinv_lw, omega_dot)
    a_rel = axpy(lam * inv_mass, n_i, a_rel)
    return a_bm, omega_dot, a_rel, lam, power, c_ddot_free, c_val, g_norm, g_m


@jitable
def rhs_into(y, p, u, mode, dy):
    """dy/dt of the 31-element state in the given contact mode, written into `dy`."""
    rhs_into_and_wall(y, p, u, mode, dy)


@jitable
def rhs_into_and_wall(y, p, u, mode, dy):
    """`rhs_into`; returns (a_bm, lam, c_ddot_free, C, |G|) of the `accelerations_and_wall` it used."""
    a_bm, omega_dot, a_rel, lam, power, c_ddot_free, c_val, g_norm, grav_m = accelerations_and_wall(
        y, p, u, mode, True
    )
    for i in range(3):
        dy[R_M + i] = y[V_M + i]
        dy[V_M + i] = grav_m[i]
        dy[R_BM + i] = y[V_BM + i]
        dy[V_BM + i] = a_bm[i]
        dy[OMEGA + i] = omega_dot[i]
        dy[RHO + i] = y[W_REL + i]
        dy[W_REL + i] = a_rel[i]
    # dC_bi/dt = -omega^x C_bi, column by column
    om0, om1, om2 = y[OMEGA], y[OMEGA + 1], y[OMEGA + 2]
    for j in range(3):
        c0 = y[DCM + j]
        c1 = y[DCM + 3 + j]
        c2 = y[DCM + 6 + j]
        dy[DCM + j] = -(om1 * c2 - om2 * c1)
        dy[DCM + 3 + j] = -(om2 * c0 - om0 * c2)
        dy[DCM + 6 + j] = -(om0 * c1 - om1 * c0)
    dy[E_FRICTION] = power
    return a_bm, lam, c_ddot_free, c_val, g_norm


@allocating
def rhs(y, p, u, mode):
    """dy/dt of the 31-element state in the given contact mode."""
    dy = np.empty(N_STATE)
    rhs_into(y, p, u, mode, dy)
    return dy


# --- contact-mode functions (events) -------------------------------------------------
@jitable
def surface_value(y, p):
    """C(q) for the contact event while free (crosses 0 upward at contact)."""
    rho_b, rhod_b, c = tank_geometry(y, p)
    return constraint_value(c, p)


@jitable
def wall_release(y, p, u):
    """(tension - f_adh, c_ddot_free) while on the wall.

    tension = (n . n_i) lam = |n_i| lam is the outward normal force the wall exerts on
    the particle (negative while it pushes). The particle may leave when tension
    exceeds f_adh and its free normal acceleration points inward (c_ddot_free < 0).
    """
    a_bm, omega_dot, a_rel, lam, power, c_ddot_free, c_val, g_norm, g_m = accelerations_and_wall(
        y, p, u, MODE_WALL, True
    )
    return g_norm * lam - p[P_FADH], c_ddot_free


@jitable
def release_indicator(y, p, u):
    """min(tension - f_adh, -c_ddot_free): positive exactly when the particle leaves.

    That is, when the wall would have to pull harder than the adhesion threshold AND
    the freed particle would move inward; its upward crossing is the separation instant.
    """
    excess, c_ddot_free = wall_release(y, p, u)
    return min(excess, -c_ddot_free)


@jitable
def resting_rebound_speed(y, p, u, band):
    """The rebound normal speed below which the bounce that left y stays within `band` of the wall.

    y is the state just after the rebound. Leaving at normal speed v (relative to the
    wall), C starts at 0 with dC/dt = -|G| v and d2C/dt2 = c_ddot_free, the free normal
    acceleration (the wall's acceleration into the particle and the curvature term); if that is
    positive (the wall accelerates into the particle) the particle comes back having gone
    |G|^2 v^2 / (2 c_ddot_free) deep in C. Below v = sqrt(2 c_ddot_free band) / |G| that
    depth is under `band`. Zero when the wall does not accelerate into the particle.
    """
    a_bm, omega_dot, a_rel, lam, power, c_ddot_free, c_val, g_norm, g_m = accelerations_and_wall(
        y, p, u, MODE_WALL, True
    )
    if c_ddot_free <= 0.0:
        return 0.0
    return math.sqrt(2.0 * c_ddot_free * band) / g_norm


@jitable
def normal_velocity_and_mass(y, p):
    """(w_n, k, n_i unit, rho_b, n_b unit): the particle's outward velocity relative to the
    wall point it touches, and the effective inverse mass k of the impact."""
    rho_b, rhod_b, c = tank_geometry(y, p)
    G = constraint_gradient(c, p)
    nb = scale(G, 1.0 / math.sqrt(dot(G, G)))
    rxn = cross(rho_b, nb)
    k = p[P_INV_MASS] + dot(rxn, mat_vec(p, P_JINV, rxn))
    return dot(rhod_b, nb), k, mat_t_vec(y, DCM, nb), rho_b, nb


@jitable
def apply_impulse(y, p, impulse):
    """Apply a collision impulse of magnitude `impulse` along the outward normal, in place.

    Particle v_p -= P n / m_P, bus v_b += P n / m_B, omega += J^-1 (rho x P n_b).
    """
    w_n, k, n_i, rho_b, nb = normal_velocity_and_mass(y, p)
    dw = mat_vec(p, P_JINV, cross(rho_b, nb))
    inv_mass = p[P_INV_MASS]
    for i in range(3):
        y[V_BM + i] += impulse * n_i[i] * p[P_INV_MB]
        y[W_REL + i] -= impulse * n_i[i] * inv_mass
        y[OMEGA + i] += impulse * dw[i]


@jitable
def impact(y, p, restitution):
    """Collision at the wall, in place: returns (impulse P, w_n, kinetic energy lost).

    P = (1 + e) w_n / k; the loss (1 - e^2) w_n^2 / (2 k) is exact for this impulse.
    """
    w_n, k, n_i, rho_b, nb = normal_velocity_and_mass(y, p)
    impulse = (1.0 + restitution) * w_n / k
    apply_impulse(y, p, impulse)
    return impulse, w_n, (1.0 - restitution * restitution) * w_n * w_n / (2.0 * k)


@jitable
def place_at_level(y, p, level):
    """Move the particle to the surface C = level (in place), keeping the system centre of mass.

    The position relative to the tank centre is scaled radially; the bus moves the
    opposite way, in proportion to the masses, so that the system centre of mass stays
    where it was.
    """
    rho_b, rhod_b, c = tank_geometry(y, p)
    d_rho_i = mat_t_vec(y, DCM, scale(c, math.sqrt((1.0 + level) / (constraint_value(c, p) + 1.0)) - 1.0))
    share = p[P_MP] / (p[P_MP] + p[P_MB])
    for i in range(3):
        y[RHO + i] += d_rho_i[i]
        y[R_BM + i] -= share * d_rho_i[i]


@jitable
def project_to_wall(y, p):
    """Put the particle exactly on the wall, in place, keeping both momenta.

    Position: `place_at_level(y, p, 0)`. Velocity: the residual normal relative velocity
    is removed by an internal (plastic) impulse, which keeps linear and angular
    momentum. Returns the kinetic energy that impulse removed.
    """
    place_at_level(y, p, 0.0)
    impulse, w_n, loss = impact(y, p, 0.0)
    return loss


@jitable
def orthonormalize_attitude(y):
    """Bring C_bi back onto the rotations, in place: C <- (3C - C C^T C) / 2.

    One Newton step of the polar decomposition: a matrix within e of orthogonal comes
    out within about e^2 (round-off, for the up to 6e-10 an integration step drifts at
    rtol 1e-8), so the attitude stays a rotation however long the run. Called after every
    accepted step and on every state a segment reports.
    """
    c = (y[DCM], y[DCM + 1], y[DCM + 2], y[DCM + 3], y[DCM + 4], y[DCM + 5])
    c = (*c, y[DCM + 6], y[DCM + 7], y[DCM + 8])
    # M = C C^T (symmetric)
    m00 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
    m11 = c[3] * c[3] + c[4] * c[4] + c[5] * c[5]
    m22 = c[6] * c[6] + c[7] * c[7] + c[8] * c[8]
    m01 = c[0] * c[3] + c[1] * c[4] + c[2] * c[5]
    m02 = c[0] * c[6] + c[1] * c[7] + c[2] * c[8]
    m12 = c[3] * c[6] + c[4] * c[7] + c[5] * c[8]
    # C <- (3 I - M) C / 2, row by row
    for j in range(3):
        c0, c1, c2 = c[j], c[3 + j], c[6 + j]
        y[DCM + j] = 0.5 * ((3.0 - m00) * c0 - m01 * c1 - m02 * c2)
        y[DCM + 3 + j] = 0.5 * (-m01 * c0 + (3.0 - m11) * c1 - m12 * c2)
        y[DCM + 6 + j] = 0.5 * (-m02 * c0 - m12 * c1 + (3.0 - m22) * c2)


# --- observables ----------------------------------------------------------------------
@jitable
def stop_value(y, stop_radius):
    """|r_b| - radius_below: crosses 0 downward when the stop condition is met."""
    r_b = add(vec(y, R_M), vec(y, R_BM))
    return math.sqrt(dot(r_b, r_b)) - stop_radius


@jitable
def separation_observables(y, p, u, mode):
    """(d, sdot, d(sdot)/dt, cos theta) of the bus relative to the CM.

    sdot = r.v / d and d(sdot)/dt = ((|v|^2 + r.a) d^2 - (r.v)^2) / d^3. At d = 0
    (co-located, as at t = 0) they take their one-sided limits' signs: sdot = |v| and
    d(sdot)/dt = |a|, both >= 0, since from co-location the separation first grows.
    """
    a_bm, omega_dot, a_rel, lam, power, c_ddot_free = accelerations(y, p, u, mode, True)
    return observables_from(y, p, a_bm)


@jitable
def observables_from(y, p, a_bm):
    """`separation_observables` given the bus acceleration a_bm that `accelerations` gives at y."""
    r = vec(y, R_BM)
    v = vec(y, V_BM)
    cos_theta = dot(vec(y, DCM), vec(p, P_XB0))
    d2 = dot(r, r)
    if d2 == 0.0:
        return 0.0, math.sqrt(dot(v, v)), math.sqrt(dot(a_bm, a_bm)), cos_theta
    d = math.sqrt(d2)
    sdot = dot(r, v) / d
    sddot = (dot(v, v) + dot(r, a_bm) - sdot * sdot) / d
    return d, sdot, sddot, cos_theta
