"""Plain-float kernels: the per-tick formulas of one configuration, one module per mechanism.

The numpy functions of ``mechanism`` and ``device.dynamics`` are the general path: any number of
links, vectorised over configurations, validated at their entry points. A 1 kHz loop handles one
configuration at a time, where numpy's per-call cost dominates, so it calls these kernels instead:
functions on plain floats, each written as its equation reads and citing it, that import nothing
but ``math`` and check nothing (their callers validate once, at start-up).

- ``serial``: a planar serial arm of any number of links with an optional transmission θ = T β
  (Section 3, Eq. 10): joint angles, joint points, endpoint and Jacobian.
- ``two_link``: the 2-link arm in closed form (Section 3, Eq. 2): endpoint and Jacobian, the SDOF
  lines' curvature, the mass matrix, the Coriolis/centrifugal torques, the kinetic energy.
- ``sdof``: the Fig. 9 verdict (Eq. 9) of one Jacobian, whatever the mechanism.
- ``two_brakes``: the passive planner's tick for any mechanism with two brakes (Sections 2 and 4, Eqs. 3-5,
  8): the reference forces A-D, the passive cone, displayability, the force approximation, Eqs. 3-4.

- ``fivebar``: the five-bar in one configuration (Section 5): the pose both ways, the joint rates (F1)
  and second rates, the least-norm torques and split, the SDOF lines and their bend, the mass matrix
  and bias of the closed chain (D1) and the simulated device's step.
- ``coulomb``: the implicit Coulomb step (C1) of brakes on joints turning at g_i · u, the one
  implementation (``mechanism.coulomb.coulomb_step`` is its arrays' form).

A new mechanism gets its own module here, with the same contract.

The contract. A kernel agrees with the general path within ``BOUND`` (below) of the scale of the
terms it sums, not to the bit: the two may round in a different order. ``tests/test_kernels.py``
checks every kernel against the general path under hypothesis over random configurations. A run
stays bit-reproducible to itself (the same code and inputs give the same floats), which the
lockstep tests check by running twice.
"""

# |kernel − general path| ≤ BOUND · scale, the scale being the sum of the magnitudes of the terms the
# formula adds (Σ l_i for a position or a Jacobian, times T's largest column sum of |T_ij| with a
# transmission; the inertias and m_k (l + c)² for the mass matrix): 2⁻⁴⁶, 64 units in the last place.
# Measured (20,000 random configurations, the same as tests/test_kernels.py draws): the 2-link kinematics
# 0 ulp, the serial arm ≤ 19 ulp (with a transmission), M ≤ 3.3 ulp, h ≤ 6 ulp.
BOUND = 2.0**-46
