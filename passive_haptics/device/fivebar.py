"""Closed-chain dynamics of the five-bar with brakes on any of its joints (the simulated device's physics).

Generalised coordinates: the endpoint itself, q = P (m). The chain's other angles follow from P by the
closed-form inverse kinematics (``mechanism.fivebar``) in the working modes of the initial pose, so the
loop-closure constraint holds exactly at every step (no constraint drift, nothing to project), and every
joint turns at θ̇_i = g_i(P) · v (F1 of ``mechanism.fivebar``). Horizontal plane, no gravity.

Kinetic energy, per link (leg k: proximal link about its base, distal link from the elbow, com at c
along the link, ω the absolute angular rate) and the handle mass m_h at P:

    T = ½ Σ_k [ I_B,k α̇_k² + m_d,k ‖v_c,k‖² + I_d,k φ̇_k² ] + ½ m_h ‖v‖²,
    I_B = I_p + m_p c_p²,  v_c,k = a_k α̇_k u'(α_k) + c_d,k φ̇_k u'(φ_k) = C_k v,
    C_k = a_k u'(α_k) g_αkᵀ + c_d,k u'(φ_k) g_φkᵀ,

so M(P) = Σ_k [ I_B g_α g_αᵀ + m_d C_kᵀ C_k + I_d g_φ g_φᵀ ] + m_h I (2 × 2, SPD away from type-1
singularities). By Kane's method (d'Alembert with the partial velocities g_α, g_φ, C_k) the equations
of motion are

    M(P) v̇ + h(P, v) = F_H + Σ_i τ_i g_i − D(P) v,                                        (D1)
    h = Σ_k [ I_B α̈⁰_k g_α + m_d C_kᵀ a⁰_c,k + I_d φ̈⁰_k g_φ ],
    a⁰_c,k = a_k (α̈⁰ u'(α) − α̇² u(α)) + c_d (φ̈⁰ u'(φ) − φ̇² u(φ)),

with α̈⁰, φ̈⁰ the angular accelerations at v̇ = 0 (``fivebar.second_rates``), D = Σ_j d_j g_j g_jᵀ the
viscous damping d_j of all five joints, F_H the user's endpoint force and τ_i the torque of brake i
(virtual work: τ_i θ̇_i = (τ_i g_i) · v).

Brakes: the time-stepping (implicit) Coulomb law of ``device/dynamics.py``, on the braked joints'
rates g_i · v⁺ instead of coordinates. Over a step h with A = M + h D and b = M v + h (F_H − h(P, v)),
semi-implicit Euler with the brake impulses p_i = h τ_i taken at the end of the step:

    A v⁺ = b + Σ_i p_i g_i,   p_i = −h c_i sgn(g_i · v⁺) (slip) or |p_i| ≤ h c_i, g_i · v⁺ = 0 (stick),

which is the optimality condition of the strictly convex problem (C1) of ``mechanism.coulomb``:
v⁺ = argmin ½ uᵀ A u − bᵀ u + h Σ c_i |g_i · u|. With redundant brakes (m > 2 rates, 2 degrees of
freedom) the friction problem has more constraints than unknowns, but the minimiser — the motion — is
unique, so the step is physical (each brake's power τ_i (g_i · v⁺) = −c_i |g_i · v⁺| ≤ 0: brakes only
dissipate; held joints have g_i · v⁺ = 0 by construction) and deterministic (``coulomb_step`` is an
exact finite enumeration, ties broken by a fixed order; held brakes' torques split by the least-norm
rule). Then P⁺ = P + h v⁺. A step that would leave the workspace or come within ``EDGE_SINE`` of a
type-1 singularity is an end stop: P stays, v⁺ = 0 (reported as ``at_edge``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from passive_haptics.mechanism import fivebar
from passive_haptics.mechanism.kernels import fivebar as kfivebar
from passive_haptics.mechanism.passive import passive_constraint

from .config import DeviceConfigError
from .params import DeviceParams
from .sim import DeviceState, Measurement

EDGE_SINE = 0.02  # |sin| of a leg's elbow angle at which the workspace ends (a mechanical end stop)


def fivebar_params(**fields) -> DeviceParams:
    """The five-bar's ``DeviceParams`` (mechanism "fivebar", its defaults for every field not given)."""
    return DeviceParams(mechanism="fivebar", **fields)


def geometry(params: DeviceParams) -> fivebar.FiveBar:
    """The ``mechanism.fivebar.FiveBar`` of five-bar device parameters (links: left, right proximal; left, right distal)."""
    L = params.link_lengths_m
    return fivebar.make_fivebar(params.base_m, L[:2], L[2:], params.assembly)


class Step(NamedTuple):
    """One physics step: v (2,) m/s after it; brake_torque (m,) N·m; brake_rate (m,) rad/s; held (m,) bool;
    brake_power_W (m,) τ_i θ̇_i ≤ 0; at_edge: an end stop held P."""

    v: np.ndarray
    brake_torque: np.ndarray
    brake_rate: np.ndarray
    held: np.ndarray
    brake_power_W: np.ndarray
    at_edge: bool


class FiveBarDynamics:
    """The five-bar's state (P, v) and its step (D1) under the implicit Coulomb law (module docstring).

    The step is the plain-float kernel ``mechanism.kernels.fivebar.FiveBarStep`` (one configuration at 1 kHz,
    where numpy's per-call cost would dominate); it agrees with the general numpy path of ``mechanism.fivebar``
    within ``kernels.BOUND`` (``tests/test_kernels.py``). P, v and θ read as arrays."""

    def __init__(self, params: DeviceParams):
        if params.mechanism != "fivebar":
            raise DeviceConfigError("mechanism", f"the five-bar's dynamics need mechanism = \"fivebar\", got {params.mechanism!r}")
        self.params = params
        fb = geometry(params)
        pose = fivebar.forward_kinematics(fb, params.q0_rad)
        if not pose.reachable:
            raise DeviceConfigError("q0_rad", "the distal links cannot meet at these base angles")
        self.fb = fb._replace(working=fivebar.working_modes(fb, pose))
        if np.any(np.abs(fivebar.singularities(pose.theta).leg_sine) <= EDGE_SINE):
            raise DeviceConfigError("q0_rad", "the initial pose is at the edge of the workspace (type-1 singularity)")
        self.brakes = list(params.brakes)
        self.kernel = kfivebar.FiveBarStep(params.base_m, params.link_lengths_m, params.link_masses_kg, params.com_m,
                                           params.inertia_com_kg_m2, params.handle_mass_kg,
                                           params.joint_damping_N_m_s_rad, self.fb.working)
        theta = pose.theta
        self._P = tuple(float(x) for x in pose.endpoint)
        self._v = (0.0, 0.0)
        self.legs = (float(theta[0]), float(theta[1]), float(theta[0] + theta[2]), float(theta[1] + theta[3]))
        self.grads = self.kernel.gradients(self.legs)

    @property
    def P(self) -> np.ndarray:
        """The endpoint (2,), m."""
        return np.array(self._P)

    @property
    def v(self) -> np.ndarray:
        """The endpoint velocity (2,), m/s."""
        return np.array(self._v)

    @v.setter
    def v(self, value) -> None:
        self._v = tuple(float(x) for x in value)

    @property
    def theta(self) -> np.ndarray:
        """The five joint angles (5,), rad (``mechanism.fivebar.JOINTS``)."""
        return np.array(kfivebar.joint_angles(self.legs))

    def gradients(self, theta=None) -> np.ndarray:
        """g_i of all five joints (5, 2), rad/m, at ``theta`` (default the current pose)."""
        if theta is not None:
            return fivebar.rate_gradients(self.fb, theta).gradients
        return np.array(self.grads[2])

    def mass_and_bias(self, theta, v):
        """M(P) (2, 2) kg and h(P, v) (2,) N of (D1) at a pose's joint angles ``theta``."""
        th = [float(x) for x in theta]
        legs = (th[0], th[1], th[0] + th[2], th[1] + th[3])
        (m11, m12, m22), h = self.kernel.mass_and_bias(legs, self.kernel.gradients(legs), *(float(x) for x in v))
        return np.array([[m11, m12], [m12, m22]]), np.array(h)

    def kinetic_energy(self) -> float:
        (m11, m12, m22), _ = self.kernel.mass_and_bias(self.legs, self.grads, *self._v)
        vx, vy = self._v
        return 0.5 * (m11 * vx * vx + 2 * m12 * vx * vy + m22 * vy * vy)

    def step_floats(self, dt: float, fx: float, fy: float, capacity):
        """``step`` in plain floats: (torque, rate, held, at_edge) per braked joint, lists."""
        self._P, self._v, self.legs, self.grads, torque, rate, held, edge = self.kernel.step(
            self._P, self._v, self.legs, self.grads, self.brakes, dt, fx, fy, capacity, EDGE_SINE)
        return torque, rate, held, edge

    def step(self, dt: float, human_force, capacity) -> Step:
        """Advance by ``dt`` s with the user's endpoint force (2,) N and brake capacities c_i (m,) N·m ≥ 0."""
        fx, fy = (float(f) for f in human_force)
        torque, rate, held, edge = self.step_floats(dt, fx, fy, [float(c) for c in capacity])
        torque, rate = np.array(torque), np.array(rate)
        return Step(self.v, torque, rate, np.array(held, dtype=bool), torque * rate, edge)


class WallRun(NamedTuple):
    """A closed-loop wall run of the simulated five-bar, one row per step.

    endpoint: (N, 2) m; penetration: (N,) m ≥ 0; brake_torque, brake_rate, brake_power_W: (N, m) N·m,
    rad/s, W (τ_i θ̇_i, ≤ 0); displayable: (N,) F_Cd was displayable; held: (N,) every brake held.
    """

    endpoint: np.ndarray
    penetration: np.ndarray
    brake_torque: np.ndarray
    brake_rate: np.ndarray
    brake_power_W: np.ndarray
    displayable: np.ndarray
    held: np.ndarray


def simulate_wall(params: DeviceParams, wall_point, wall_normal, hand, *, steps: int = 2000, dt: float = 1e-3,
                  stiffness: float = 2000.0, delta: float = 0.05, strategy: str = "nearest_reference") -> WallRun:
    """The virtual wall in closed loop, without the node graph: per sample, the penetration
    d = max(0, (p_w − P) · n_s) gives F_Cd = k d n_s (Eq. 1), ``fivebar.plan_brake_torques`` turns it into
    capacities from the sensed rates (Eqs. 3-5, 8), and the brakes hold them over the next sample (one
    sample late, as a real loop; Eq. 4's pullback release from the least-norm split of the hand's force) while ``FiveBarDynamics.step`` moves the chain under the hand's force
    ``hand(t, P)`` (N). Deterministic."""
    dyn = FiveBarDynamics(params)
    m = len(dyn.brakes)
    n_s = np.asarray(wall_normal, dtype=float)
    n_s = n_s / np.hypot(*n_s)
    p_w = np.asarray(wall_point, dtype=float)
    out = {k: np.zeros((steps, m)) for k in ("torque", "rate", "power")}
    endpoint, pen = np.zeros((steps, 2)), np.zeros(steps)
    shown, held = np.zeros(steps, dtype=bool), np.zeros(steps, dtype=bool)
    capacity = np.zeros(m)
    for k in range(steps):
        push = np.asarray(hand(k * dt, dyn.P.copy()), dtype=float)
        s = dyn.step(dt, push, capacity)
        d = max(0.0, float((p_w - dyn.P) @ n_s))
        desc = fivebar.BrakeKinematics(np.eye(2), dyn.gradients()[dyn.brakes])
        plan = fivebar.plan_brake_torques(desc, s.brake_rate, stiffness * d * n_s, delta, strategy)
        # Eq. 4 at rest: a joint's brake lets go when the user's torque there (the least-norm split of the
        # sensed push) has the sign of the planned one, i.e. the user pulls back from the wall
        capacity = passive_constraint(s.brake_rate, plan.torque, fivebar.least_torques(desc, push), delta).capacity
        endpoint[k], pen[k], shown[k], held[k] = dyn.P, d, plan.displayable, bool(s.held.all())
        out["torque"][k], out["rate"][k], out["power"][k] = s.brake_torque, s.brake_rate, s.brake_power_W
    return WallRun(endpoint, pen, out["torque"], out["rate"], out["power"], shown, held)


class FiveBarSimDevice:
    """The simulated five-bar as a device: what ``sim_device`` steps (``SimDevice``'s interface: ``n`` brakes,
    ``command``, ``step``, ``measurement``, ``state``, ``t_s``, ``operator``), one sample per step.

    Per substep h (``max_substep_s``): the brake currents' lag (exact for a held command), c_i = k_t,i i_i;
    the hand's endpoint force F_H at the start of the substep; ``FiveBarDynamics.step``. The sensors, one per
    braked joint (in ``brakes`` order): an encoder on its angle, the velocity estimator, and a torque sensor
    reading the least-norm split of F_H over the braked joints (``fivebar.least_torques``, what the planner's
    Eq. 4 takes as τ_H). The first two braked joints are the base joints (``parse_brakes`` sorts; the live
    five-bar brakes both): their angles give the pose by forward kinematics.
    """

    def __init__(self, params: DeviceParams, operator=None):
        from .sensors import Encoder, TorqueSensor, VelocityEstimator

        self.params, self.operator = params, operator
        self.dyn = FiveBarDynamics(params)
        self.brakes = list(params.brakes)
        self.n = m = len(self.brakes)
        self.rng = np.random.default_rng(params.seed)
        self.encoders = [Encoder(params.counts_per_rev) for _ in range(m)]
        self.estimator = VelocityEstimator(m, params.velocity_cutoff_Hz)
        self.torque_sensor = TorqueSensor(params.torque_noise_N_m, self.rng)
        self._tau_lag, self._kt = np.asarray(params.brake_time_constant_s), [float(k) for k in params.torque_constant_N_m_A]
        # per braked joint, plain floats: the step runs at 1 kHz (``kernels.fivebar``)
        self._i_cmd, self._i, self._tau_b, self._rate = [0.0] * m, [0.0] * m, [0.0] * m, [0.0] * m
        self._held = [False] * m
        self._t_ns, self.t_s, self._dissipated = 0, 0.0, 0.0
        self._human()
        q = [e.angle(x) for e, x in zip(self.encoders, self.dyn.theta[self.brakes])]
        self.estimator.reset(q, [0.0] * m)
        self.measurement = Measurement(0.0, tuple(q), (0.0,) * m, self.torque_sensor.measure(self._tau_h), (True,) * m)

    def command(self, current_A, enable=None) -> None:
        """Brake-driver set-points (A, clipped to [0, max_current_A]; a disabled brake's current goes to 0)."""
        if len(current_A) != self.n or (enable is not None and len(enable) != self.n):
            raise ValueError(f"current_A, enable: expected {self.n} values each")
        cur = np.asarray(current_A, dtype=float)
        if not np.isfinite(cur).all():
            raise ValueError(f"current_A: expected finite currents in A, got {list(current_A)}")
        on = np.ones(self.n, dtype=bool) if enable is None else np.asarray(enable, dtype=bool)
        self._i_cmd = np.where(on, np.clip(cur, 0.0, self.params.max_current_A), 0.0).tolist()

    def _human(self) -> None:
        self._force = (0.0, 0.0) if self.operator is None else tuple(
            float(f) for f in self.operator.force(self.t_s, self.dyn._P, self.dyn._v))
        g = self.dyn.grads[2]
        self._tau_h = kfivebar.least_torques([g[i] for i in self.brakes], *self._force)

    def step(self, dt_s: float, current_A=None, enable=None) -> Measurement:
        """Advance by ``dt_s`` (s) and sample the sensors once at the end."""
        if not dt_s > 0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s: expected a step > 0 s, got {dt_s!r}")
        if current_A is not None:
            self.command(current_A, enable)
        steps = max(1, math.ceil(dt_s / self.params.max_substep_s - 1e-9))
        h, dt_ns = dt_s / steps, round(dt_s * 1e9)
        gain = np.where(self._tau_lag == 0, 1.0,
                        -np.expm1(-h / np.where(self._tau_lag == 0, 1.0, self._tau_lag))).tolist()
        kt = self._kt
        t0 = self._t_ns
        for k in range(1, steps + 1):
            self._i = [i + (c - i) * g for i, c, g in zip(self._i, self._i_cmd, gain)]
            self._tau_b, self._rate, self._held, _ = self.dyn.step_floats(h, *self._force, [t * i for t, i in zip(kt, self._i)])
            self._dissipated -= h * sum(t * r for t, r in zip(self._tau_b, self._rate))
            self.t_s = (t0 + dt_ns * k // steps) * 1e-9
            self._human()
        self._t_ns = t0 + dt_ns
        theta = kfivebar.joint_angles(self.dyn.legs)
        q = [e.angle(theta[i]) for e, i in zip(self.encoders, self.brakes)]
        qdot = self.estimator.update(q, dt_s)
        self.measurement = Measurement(self.t_s, tuple(q), qdot, self.torque_sensor.measure(self._tau_h),
                                       (self.estimator.primed,) * self.n)
        return self.measurement

    def kinetic_energy(self) -> float:
        return self.dyn.kinetic_energy()

    def state(self) -> DeviceState:
        """The true state (``DeviceState``; per braked joint: angles, rates, currents, torques, stuck)."""
        cap = [k * i for k, i in zip(self._kt, self._i)]
        P = self.dyn._P
        target = P if self.operator is None else self.operator.target(self.t_s)
        theta = kfivebar.joint_angles(self.dyn.legs)
        return DeviceState(self.t_s, tuple(theta[i] for i in self.brakes), tuple(self._rate), tuple(self._i), tuple(cap),
                           tuple(self._tau_b), tuple(bool(h and c > 0) for h, c in zip(self._held, cap)), tuple(self._tau_h),
                           tuple(self._force), tuple(target), P, self.dyn._v, self.kinetic_energy(), self._dissipated)
