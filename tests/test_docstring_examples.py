"""The worked examples in the library's docstrings run as doctests, so they cannot drift from the code."""

from __future__ import annotations

import doctest
import importlib

import pytest

# Modules whose docstrings carry ``>>>`` examples (the paper's worked example and friends).
MODULES = (
    "passive_haptics.mechanism.kinematics",
    "passive_haptics.mechanism.kernels.serial",
    "passive_haptics.mechanism.kernels.two_link",
    "passive_haptics.mechanism.kernels.sdof",
    "passive_haptics.mechanism.kernels.two_brakes",
    "passive_haptics.mechanism.kernels.coulomb",
    "passive_haptics.mechanism.fme",
    "passive_haptics.mechanism.passive",
    "passive_haptics.mechanism.planner",
    "passive_haptics.mechanism.guidance",
    "passive_haptics.mechanism.workspace",
    "passive_haptics.mechanism.fivebar",
    "passive_haptics.mechanism.coulomb",
    "passive_haptics.environment.walls",
    "passive_haptics.environment.scene",
    "passive_haptics.device.dynamics",
)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_hold(name):
    # import_module, not attribute access: ``mechanism.fme`` the attribute is the function fme().
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE, report=False)
    assert result.attempted > 0, f"{name} has no docstring examples"
    assert result.failed == 0, f"{result.failed} of {result.attempted} docstring examples of {name} fail (run pytest -s)"


def test_the_main_functions_have_examples():
    # The public entry points a reader starts from each show input -> output.
    from passive_haptics import mechanism
    from passive_haptics.environment import contact

    documented = [mechanism.forward_kinematics, mechanism.jacobian, mechanism.cvt_transmission, mechanism.fme,
                  mechanism.reference_forces, mechanism.passive_cone, mechanism.passive_constraint,
                  mechanism.is_displayable, mechanism.approximate_force, mechanism.plan_brake_torques,
                  mechanism.sdof_tangents, mechanism.sdof_coefficients, mechanism.guidance_verdict,
                  mechanism.simulate_guidance, contact]
    missing = [f.__name__ for f in documented if ">>> " not in (f.__doc__ or "")]
    assert not missing, f"no docstring example in {missing}"
