"""Workspace indices (Section 6)."""

import numpy as np
import pytest

from passive_haptics import mechanism as mech

J = mech.jacobian([1, 1], np.radians([45, 90]))


def test_displayable_fraction_of_the_paper_configuration():
    # Velocity cones of 45° and 135° alternate; each passive FME is the polar cone
    # (135° and 45°): (4 · 45 · 135) / 360² = 0.1875.
    assert abs(mech.displayable_fraction(J, 72, 720) - 0.1875) < 0.01


def test_worst_angle_of_the_paper_configuration():
    # Narrowest passive FME is 45° wide: the worst force is 180° − 22.5° from it.
    assert abs(np.degrees(mech.worst_angle(J, 72, 720)) - 157.5) <= 0.5


def test_indices_are_vectorised_and_nan_where_singular():
    th = np.radians([[45, 90], [10, 0], [30, 120]])
    Js = mech.jacobian([1, 1], th)
    frac = mech.displayable_fraction(Js)
    assert np.isnan(frac[1]) and np.isfinite(frac[[0, 2]]).all()
    assert np.isclose(frac[0], mech.displayable_fraction(Js[0]))
    assert np.isnan(mech.worst_angle(Js)[1])


def test_redundant_arm_widens_the_passive_fme():
    # A 3-link holding one brake can realise each velocity three ways: more is displayable.
    J3 = mech.jacobian([1, 0.7, 0.3], np.radians([45, 80, 40]))
    J2 = mech.jacobian([1, 1], np.radians([45, 90]))
    assert mech.displayable_fraction(J3) > mech.displayable_fraction(J2)
    assert mech.worst_angle(J3) < mech.worst_angle(J2)


def test_workspace_grid_reaches_its_points():
    for links in ([1, 0.6], [1, 0.6, 0.3]):
        g = mech.workspace_grid(links, 9, postures=6)
        X, Y = np.meshgrid(g.x, g.y)
        ok = np.all(np.isfinite(g.theta), axis=-1)
        assert ok.any()
        x = mech.forward_kinematics(links, np.where(ok[..., None], g.theta, 0.0))
        target = np.broadcast_to(np.stack([X, Y], -1)[:, :, None, :], x.shape)
        assert np.allclose(x[ok], target[ok], atol=1e-9)
        r = np.hypot(X, Y)
        assert not ok[r > sum(links) + 1e-9].any()


def test_inverse_kinematics_elbow_branches():
    p = mech.forward_kinematics([1, 1], np.radians([45, 90]))
    assert np.allclose(np.degrees(mech.inverse_kinematics_2link(1, 1, p, +1)), [45, 90])
    down = mech.inverse_kinematics_2link(1, 1, p, -1)
    assert down[1] < 0 and np.allclose(mech.forward_kinematics([1, 1], down), p)
    assert np.isnan(mech.inverse_kinematics_2link(1, 1, [3.0, 0], +1)).all()


@pytest.mark.parametrize("kw, argument", [
    (dict(links=[1]), "links"), (dict(links=[1, -1]), "links"), (dict(links=[1, np.nan]), "links"),
    (dict(links=[1, 1], grid=0), "grid"), (dict(links=[1, 1, 1], postures=0), "postures"),
])
def test_workspace_grid_validates(kw, argument):
    with pytest.raises(mech.MechanismError) as err:
        mech.workspace_grid(**{"grid": 5, **kw})
    assert err.value.argument == argument
