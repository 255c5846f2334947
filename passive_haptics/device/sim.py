"""The simulated brake-based arm: dynamics, brakes, sensors and (optionally) the scripted hand.

``SimDevice`` is what a ``sim_device`` node (and a CAN device emulator) drives:
``command()`` sets the brake-driver inputs (held until the next command, like a
driver), ``step(dt)`` advances the physics and samples the sensors once at the
end of the step, ``measurement`` is that sample and ``state()`` the true state.

Integration (per substep of length h = dt / ceil(dt / max_substep_s)):
1. brake current lag, exact for a held command: i += (i_cmd − i)(1 − e^(−h/τ)), c = k_t i;
2. conservative kick with the human torque at the start of the substep:
   w = q̇ + h M⁻¹ (τ_H − h(q, q̇));
3. brakes and damping, the implicit Coulomb step of ``dynamics`` (exact stick,
   τ_B θ̇ ≤ 0, never adds energy); q̇⁺ = u;
4. drift q⁺ = q + h q̇⁺ (semi-implicit Euler);
5. energy consistency: the explicit Coriolis kick and the drift each change the
   kinetic energy at O(h), cancelling only to O(h²) with either sign. q̇⁺ is
   rescaled (by 1 + O(h²), which keeps held joints at exactly 0 and every sign)
   so that T(q⁺, q̇⁺) = T(q, q̇) + W_H + ΔT_brakes+damping with the human work
   W_H = ½ h τ_H · (q̇ + w). Hence a free undamped arm keeps its energy, and with
   no human torque the kinetic energy never increases, to rounding.
Two links take the plain-float kernel ``mechanism.kernels.two_link`` (numpy's call overhead would
dominate); ``general=True`` forces the numpy n-link path, which agrees with it within
``kernels.BOUND`` on one substep (tests/test_kernels.py).

With a transmission θ = T β (``DeviceParams.transmission``, the tendon-coupled
arm of Eq. 10) the state is the brake coordinates β, β̇ (what the brakes act on
and the encoders on the brake shafts measure) and the steps above run on the
dynamics in β of ``dynamics`` (M_β = Tᵀ M T, h_β, D_β, τ_H,β = J_βᵀ F), always
on the numpy path: the brakes still hold or slip exactly and τ_B,i β̇_i ≤ 0.
``q_rad``/``qdot_rad_s``/``brake_torque_N_m`` of the state and the measurement are then β, β̇, τ_β.
"""

from __future__ import annotations

import math
from operator import mul
from typing import NamedTuple

import numpy as np

from passive_haptics.mechanism.kernels.serial import endpoint_and_jacobian
from passive_haptics.mechanism.kernels import two_link
from passive_haptics.mechanism.kernels.two_link import TwoLinkDynamics, kinetic_energy

from .dynamics import ArmDynamics, brake_step, brake_step_2
from .operator import ScriptedOperator
from .params import DeviceParams
from .sensors import Encoder, TorqueSensor, VelocityEstimator

# Below this kinetic energy (J) the energy rescaling is skipped: rounding dominates there.
_ENERGY_FLOOR_J = 1e-18
# Largest rescaling factor; it only ever lowers energy further, so the guarantee holds.
_MAX_SCALE = 1.1


def _energy_scale(target_J: float, after_J: float) -> float:
    """Step 5: the factor that brings the kinetic energy after the drift to the target (1 below the floor)."""
    if after_J <= _ENERGY_FLOOR_J:
        return 1.0
    return min(math.sqrt(max(target_J, 0.0) / after_J), _MAX_SCALE)


class DeviceState(NamedTuple):
    """True state of the simulated device at ``t_s`` (s); tuples of floats, one per joint unless noted.

    q_rad, qdot_rad_s: joint angles (rad) and velocities (rad/s).
    brake_current_A: effective brake current after the lag, A.
    brake_capacity_N_m: friction capacity c_i = k_t,i i_i, N·m.
    brake_torque_N_m: brake torque τ_B applied over the last substep, N·m (τ_B,i θ̇_i ≤ 0).
    stuck: per joint, held by its brake at the end of the step (θ̇_i = 0 exactly).
    tau_h_N_m: human joint torque τ_H at the end of the step, N·m.
    hand_force_N: the scripted hand's endpoint force [fx, fy], N ((0, 0) without an operator).
    hand_target_m: the hand's target [x, y], m (the endpoint itself without an operator).
    endpoint_m, endpoint_velocity_m_s: endpoint position (m) and velocity (m/s).
    kinetic_energy_J: T = ½ q̇ᵀ M q̇, J.
    brake_dissipated_J: energy the brakes have dissipated since the start, J (≥ 0, non-decreasing).
    """

    t_s: float
    q_rad: tuple
    qdot_rad_s: tuple
    brake_current_A: tuple
    brake_capacity_N_m: tuple
    brake_torque_N_m: tuple
    stuck: tuple
    tau_h_N_m: tuple
    hand_force_N: tuple
    hand_target_m: tuple
    endpoint_m: tuple
    endpoint_velocity_m_s: tuple
    kinetic_energy_J: float
    brake_dissipated_J: float


class Measurement(NamedTuple):
    """What the sensors report at ``t_s`` (s): the fields of a ``JointState`` message.

    q_rad: quantised encoder angles, rad. qdot_rad_s: estimated velocities, rad/s.
    tau_h_N_m: noisy human torques, N·m. valid: per joint, the estimator is primed.
    """

    t_s: float
    q_rad: tuple
    qdot_rad_s: tuple
    tau_h_N_m: tuple
    valid: tuple


class SimDevice:
    """The simulated device. ``params``: ``DeviceParams`` (defaults if None); ``operator``: the scripted
    hand (None: only the human torque passed to ``step``); ``general``: use the n-link numpy path."""

    def __init__(self, params: DeviceParams | None = None, operator: ScriptedOperator | None = None,
                 general: bool = False):
        p = DeviceParams() if params is None else params
        self.params = p
        self.operator = operator
        self.n = n = p.joints
        self._T = None if p.transmission is None else np.array(p.transmission, dtype=float)
        self._T_rows = None if p.transmission is None else [list(r) for r in p.transmission]
        self._two = n == 2 and not general and self._T is None
        self._arm = ArmDynamics(p.link_lengths_m, p.link_masses_kg, p.com_m, p.inertia_com_kg_m2)
        self._arm2 = TwoLinkDynamics(p.link_lengths_m, p.link_masses_kg, p.com_m, p.inertia_com_kg_m2) if n == 2 else None
        # D_β = Tᵀ D T: the joints' viscous damping seen from the brake coordinates
        D = np.diag(p.joint_damping_N_m_s_rad)
        self._D = D if self._T is None else self._T.T @ D @ self._T
        self._links = list(p.link_lengths_m)
        self._l1, self._l2 = (self._links + [0.0, 0.0])[:2]
        self._kt = list(p.torque_constant_N_m_A)
        self._imax = list(p.max_current_A)
        self._damp = list(p.joint_damping_N_m_s_rad)
        self._tau_lag = list(p.brake_time_constant_s)
        self.rng = np.random.default_rng(p.seed)
        self.encoders = [Encoder(p.counts_per_rev) for _ in range(n)]
        self.estimator = VelocityEstimator(n, p.velocity_cutoff_Hz)
        self.torque_sensor = TorqueSensor(p.torque_noise_N_m, self.rng)
        self._t_ns = 0  # integer clock: t_s = _t_ns · 1e-9 does not drift over millions of ticks
        self.t_s = 0.0
        self._i_cmd = [0.0] * n
        self._i = [0.0] * n
        self._tau_b = [0.0] * n
        self._dissipated = 0.0
        self._gain_h = -1.0
        self._gain = [1.0] * n
        self._ext = [0.0] * n
        self._no_ext = [0.0] * n  # step() without an extra human torque (never mutated)
        self._step_dt_s, self._steps = None, None  # step(): the last step length, (substeps, h, dt in ns) of it
        self.set_state(p.q0_rad, p.qdot0_rad_s)

    # ----------------------------------------------------------------- inputs
    def command(self, current_A, enable=None) -> None:
        """Brake-driver set-points, held until the next command: currents (A, clipped to [0, max_current_A])
        and enable flags (None: all enabled; a disabled brake's current goes to 0 through the lag)."""
        if len(current_A) != self.n:
            raise ValueError(f"current_A: expected {self.n} currents, got {len(current_A)}")
        if enable is not None and len(enable) != self.n:
            raise ValueError(f"enable: expected {self.n} flags, got {len(enable)}")
        cmd = []
        for i, c in enumerate(current_A):
            c = float(c)
            if not math.isfinite(c):
                raise ValueError(f"current_A[{i}]: expected a finite current in A, got {c!r}")
            on = True if enable is None else bool(enable[i])
            cmd.append(min(max(c, 0.0), self._imax[i]) if on else 0.0)
        self._i_cmd = cmd

    def set_state(self, q_rad, qdot_rad_s=None) -> None:
        """Place the arm at angles (rad) and velocities (rad/s, default rest); re-primes the sensors."""
        if len(q_rad) != self.n or (qdot_rad_s is not None and len(qdot_rad_s) != self.n):
            raise ValueError(f"q_rad, qdot_rad_s: expected {self.n} values each")
        self._q = [float(x) for x in q_rad]
        self._v = [0.0] * self.n if qdot_rad_s is None else [float(x) for x in qdot_rad_s]
        self._mass = self._mass_matrix(self._q)
        self._human_at(self.t_s)
        q_meas = [e.angle(x) for e, x in zip(self.encoders, self._q)]
        self.estimator.reset(q_meas, self._v)
        self.measurement = Measurement(self.t_s, tuple(q_meas), tuple(self._v),
                                       self.torque_sensor.measure(self._tau_h), (True,) * self.n)

    def set_transmission(self, transmission) -> None:
        """A new transmission θ = T' β' (the CVT turned the ratio, ``passive_haptics.device.cvt``), from now on.

        The arm does not jump: θ and θ̇ stay, the brake coordinates are re-expressed, β' = T'⁻¹ T β
        (the pulley's coordinate is re-referenced; the brake shafts keep their currents and the kinetic
        energy, ½ θ̇ᵀ M θ̇, is unchanged). The encoders and the velocity estimate follow the same map.
        """
        if self._T is None:
            raise ValueError("transmission: this device has none to change (brakes on the joints)")
        T = np.array(transmission, dtype=float)
        if T.shape != self._T.shape:
            raise ValueError(f"transmission: expected {self.n}×{self.n}, got shape {T.shape}")
        A = np.linalg.solve(T, self._T)  # β' = A β
        self._q = (A @ np.array(self._q)).tolist()
        self._v = (A @ np.array(self._v)).tolist()
        self._T, self._T_rows = T, T.tolist()
        self._D = T.T @ np.diag(self.params.joint_damping_N_m_s_rad) @ T
        self._mass = self._mass_matrix(self._q)
        self.estimator.transform(A.tolist())
        self._human_at(self.t_s)

    # ---------------------------------------------------------------- physics
    def _mass_matrix(self, q):
        if self._two:
            return self._arm2.mass_matrix(q[1])
        if self._T is not None and self.n == 2:  # the 2-link closed form in θ, then M_β = Tᵀ M T
            T = self._T
            m11, m12, m22 = self._arm2.mass_matrix(float(T[1, 0] * q[0] + T[1, 1] * q[1]))
            return T.T @ np.array([[m11, m12], [m12, m22]]) @ T
        if self._T is not None:
            return self._arm.mass_matrix_beta(q, self._T)
        return self._arm.mass_matrix(q)

    def _bias_beta(self, q, v):
        """h_β = Tᵀ h(T β, T β̇) (the 2-link closed form for two links)."""
        T = self._T
        if self.n == 2:
            th, thd = T @ q, T @ v
            return T.T @ np.array(self._arm2.bias(float(th[1]), float(thd[0]), float(thd[1])))
        return self._arm.bias_beta(q, v, T)

    def _human_at(self, t_s: float) -> None:
        """τ_H = Jᵀ F_hand + external torque (Eq. 5) at the current (q, q̇), with the endpoint x and ẋ = J q̇."""
        if self._two:  # the same on two floats each: the 2-link device's every substep
            q1, q2 = self._q
            (x, y), ((j11, j12), (j21, j22)) = two_link.endpoint_and_jacobian(self._l1, self._l2, q1, q2)
            v1, v2 = self._v
            self._x, self._xdot = (x, y), (j11 * v1 + j12 * v2, j21 * v1 + j22 * v2)
            e1, e2 = self._ext
            if self.operator is None:
                self._force, self._tau_h = (0.0, 0.0), [e1, e2]
                return
            fx, fy = self._force = self.operator.force(t_s, self._x, self._xdot)
            self._tau_h = [j11 * fx + j21 * fy + e1, j12 * fx + j22 * fy + e2]
            return
        (x, y), (jx, jy) = endpoint_and_jacobian(self._links, self._q, self._T_rows)
        v = self._v
        self._x, self._xdot = (x, y), (sum(map(mul, jx, v)), sum(map(mul, jy, v)))
        if self.operator is None:
            self._force = (0.0, 0.0)
            self._tau_h = list(self._ext)
            return
        fx, fy = self._force = self.operator.force(t_s, self._x, self._xdot)
        self._tau_h = [a * fx + c * fy + e for a, c, e in zip(jx, jy, self._ext)]

    def _lag_gains(self, h: float) -> None:
        self._gain_h = h
        self._gain = [1.0 if tau == 0 else -math.expm1(-h / tau) for tau in self._tau_lag]

    def _lag(self, h: float):
        if h != self._gain_h:
            self._lag_gains(h)
        cur = self._i
        for i in range(self.n):
            cur[i] += (self._i_cmd[i] - cur[i]) * self._gain[i]
        return [k * c * h for k, c in zip(self._kt, cur)]  # impulse bounds h c_i, N·m·s

    def _substep2(self, h: float, t_end_s: float) -> None:
        # Steps 1-5 of the module docstring on two floats each (``_lag``, ``_substep_n`` and ``_finish`` for
        # n joints); M, h, T and J from the 2-link kernel.
        if h != self._gain_h:
            self._lag_gains(h)
        (i1, i2), (g1, g2), (c1, c2) = self._i, self._gain, self._i_cmd
        i1, i2 = i1 + (c1 - i1) * g1, i2 + (c2 - i2) * g2  # 1. brake current lag
        self._i = [i1, i2]
        kt1, kt2 = self._kt
        k1, k2 = kt1 * i1 * h, kt2 * i2 * h  # impulse bounds h c_i, N·m·s
        (q1, q2), (v1, v2), (t1, t2) = self._q, self._v, self._tau_h
        m11, m12, m22 = self._mass
        arm = self._arm2
        hq1, hq2 = arm.bias(q2, v1, v2)
        b1 = m11 * v1 + m12 * v2 + h * (t1 - hq1)  # 2. b = M w = M q̇ + h (τ_H − h(q, q̇))
        b2 = m12 * v1 + m22 * v2 + h * (t2 - hq2)
        d1, d2 = self._damp
        u1, u2, p1, p2 = brake_step_2(m11 + h * d1, m12, m22 + h * d2, b1, b2, k1, k2)  # 3. brakes, damping
        det = m11 * m22 - m12 * m12
        w1, w2 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det  # w = M⁻¹ b, the brake-free velocity
        work_h = 0.5 * h * (t1 * (v1 + w1) + t2 * (v2 + w2))  # W_H
        braking = kinetic_energy(m11, m12, m22, u1, u2) - 0.5 * (b1 * w1 + b2 * w2)  # ΔT of brakes and damping
        target = kinetic_energy(m11, m12, m22, v1, v2) + work_h + braking
        q1, q2 = q1 + h * u1, q2 + h * u2  # 4. drift
        self._mass = n11, n12, n22 = arm.mass_matrix(q2)
        s = _energy_scale(target, kinetic_energy(n11, n12, n22, u1, u2))  # 5. energy consistency
        v1, v2 = s * u1, s * u2
        self._q, self._v = [q1, q2], [v1, v2]
        self._tau_b = [p1 / h, p2 / h]
        self._dissipated -= p1 * v1 + p2 * v2
        self.t_s = t_end_s
        self._human_at(t_end_s)

    def _substep_n(self, h: float, t_end_s: float) -> None:
        k = np.array(self._lag(h))
        q, v, tau = np.array(self._q), np.array(self._v), np.array(self._tau_h)
        M = self._mass
        bias = self._arm.bias(q, v) if self._T is None else self._bias_beta(q, v)
        b = M @ v + h * (tau - bias)
        A = M + h * self._D
        if self.n == 2:  # the exact 2×2 solver (a transmission couples the brakes: a12 carries D_β too)
            u1, u2, p1, p2 = brake_step_2(A[0, 0], A[0, 1], A[1, 1], b[0], b[1], k[0], k[1])
            u, p = np.array([u1, u2]), np.array([p1, p2])
        else:
            u, p = brake_step(A, b, k)
        w = np.linalg.solve(M, b)
        target = 0.5 * (v @ M @ v) + 0.5 * h * tau @ (v + w) + 0.5 * (u @ M @ u) - 0.5 * (b @ w)
        q = q + h * u
        self._mass = self._mass_matrix(q)
        s = _energy_scale(target, 0.5 * (u @ self._mass @ u))
        self._finish(h, t_end_s, q.tolist(), (s * u).tolist(), p.tolist())

    def _finish(self, h: float, t_end_s: float, q, v, p) -> None:
        self._q, self._v = q, v
        self._tau_b = [x / h for x in p]
        self._dissipated -= sum(x * y for x, y in zip(p, v))
        self.t_s = t_end_s
        self._human_at(self.t_s)

    def step(self, dt_s: float, current_A=None, enable=None, tau_h_N_m=None) -> Measurement:
        """Advance by ``dt_s`` (s) and sample the sensors once at the end; returns the ``Measurement``.

        current_A, enable: optional new brake command (see ``command``); otherwise the last one holds.
        tau_h_N_m: extra human joint torque (N·m) held over this step, added to the operator's.
        """
        if not dt_s > 0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s: expected a step > 0 s, got {dt_s!r}")
        if current_A is not None:
            self.command(current_A, enable)
        if tau_h_N_m is None:
            ext = self._no_ext
        else:
            ext = [float(x) for x in tau_h_N_m]
            if len(ext) != self.n or not all(math.isfinite(x) for x in ext):
                raise ValueError(f"tau_h_N_m: expected {self.n} finite torques in N·m")
        if ext != self._ext:
            self._ext = ext
            self._human_at(self.t_s)
        if dt_s != self._step_dt_s:  # the substeps of a step of this length, formed once per length
            steps = max(1, math.ceil(dt_s / self.params.max_substep_s - 1e-9))
            self._step_dt_s, self._steps = dt_s, (steps, dt_s / steps, round(dt_s * 1e9))
        steps, h, dt_ns = self._steps
        substep = self._substep2 if self._two else self._substep_n
        t0_ns = self._t_ns
        for k in range(1, steps + 1):
            substep(h, (t0_ns + dt_ns * k // steps) * 1e-9)
        self._t_ns = t0_ns + dt_ns
        q_meas = [e.angle(x) for e, x in zip(self.encoders, self._q)]
        qdot = self.estimator.update(q_meas, dt_s)
        self.measurement = Measurement(self.t_s, tuple(q_meas), qdot, self.torque_sensor.measure(self._tau_h),
                                       (self.estimator.primed,) * self.n)
        return self.measurement

    # ---------------------------------------------------------------- outputs
    def kinetic_energy(self) -> float:
        """T = ½ q̇ᵀ M(q) q̇ of the current state, J."""
        v = self._v
        if self._two:
            return kinetic_energy(*self._mass, v[0], v[1])
        return 0.5 * float(np.asarray(v) @ self._mass @ np.asarray(v))

    def state(self) -> DeviceState:
        """The true state (see ``DeviceState``)."""
        cap = tuple(map(mul, self._kt, self._i))  # k_t,i i_i
        target = self._x if self.operator is None else self.operator.target(self.t_s)
        return DeviceState(self.t_s, tuple(self._q), tuple(self._v), tuple(self._i), cap, tuple(self._tau_b),
                           tuple([x == 0.0 and c > 0.0 for x, c in zip(self._v, cap)]), tuple(self._tau_h),
                           tuple(self._force), tuple(target), tuple(self._x), tuple(self._xdot),
                           self.kinetic_energy(), self._dissipated)
