import numpy as np
import pytest

from plant_sim.model.profile import HoistingProfile, profile_state
from plant_sim.model.statics import static_sharing

NOMINAL = HoistingProfile(l0=900.0, lift=832.0, a_h=0.65, v_max=13.0)


def test_nominal_profile_has_the_papers_stage_times_and_lengths():
    assert NOMINAL.t1 == pytest.approx(20.0)
    assert NOMINAL.t2 == pytest.approx(64.0)
    assert NOMINAL.tf == pytest.approx(84.0)
    s, sd, sdd, l, v, vdot = NOMINAL.evaluate(np.array([20.0, 64.0, 84.0]))
    assert s == pytest.approx([130.0, 702.0, 832.0])
    assert l[-1] == pytest.approx(68.0)


def test_transport_velocity_is_dl_dt_and_negative_while_hoisting_up():
    t = np.linspace(0.01, 83.99, 2001)
    s, sd, sdd, l, v, vdot = NOMINAL.evaluate(t)
    assert np.all(v < 0)
    # central difference of l matches v, of v matches vdot away from the stage switches
    h = 1e-4
    lp = NOMINAL.evaluate(t + h)[3]
    lm = NOMINAL.evaluate(t - h)[3]
    assert np.allclose((lp - lm) / (2 * h), v, atol=1e-6)
    assert np.all(vdot[t < 20.0] == -0.65)
    assert np.all(vdot[(t > 64.0)] == 0.65)


def test_velocity_is_continuous_and_position_integrates_velocity():
    t = np.linspace(0.0, NOMINAL.tf, 84001)
    s, sd, *_ = NOMINAL.evaluate(t)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (sd[1:] + sd[:-1]) * np.diff(t))])
    assert np.max(np.abs(integral - s)) < 1e-5


@pytest.mark.parametrize("v_max", [9.0, 11.0, 13.0])
def test_speed_variants_keep_the_lift_distance(v_max):
    p = NOMINAL.with_v_max(v_max)
    assert p.evaluate(p.tf)[0] == pytest.approx(832.0)
    assert p.t1 == pytest.approx(v_max / 0.65)


@pytest.mark.parametrize("a_h", [0.5, 0.65, 0.8])
def test_acceleration_variants_keep_the_lift_distance(a_h):
    p = NOMINAL.with_acceleration(a_h)
    assert p.evaluate(p.tf)[0] == pytest.approx(832.0)
    assert p.evaluate(p.t1)[1] == pytest.approx(13.0)


def test_profile_rejects_an_unreachable_speed_and_names_the_limit():
    with pytest.raises(ValueError, match="v_max"):
        HoistingProfile(l0=900.0, lift=100.0, a_h=0.65, v_max=13.0)


def test_conveyance_is_at_rest_outside_the_cycle():
    prof = NOMINAL.as_array()
    assert profile_state(-1.0, prof)[1] == 0.0
    assert profile_state(100.0, prof)[1] == 0.0
    assert profile_state(100.0, prof)[3] == pytest.approx(68.0)


def test_static_sharing_reproduces_the_papers_nominal_numbers():
    st = static_sharing(ms=40000.0, g=9.8, a=3.0, e=0.06, eta_max=0.1)
    assert st.T1s == pytest.approx(199920.0, abs=1e-9)
    assert st.T2s == pytest.approx(192080.0, abs=1e-9)
    assert st.eta_s == pytest.approx(0.02)
    assert st.kb == pytest.approx(0.08)
    # Eq. 1-2: force and moment balance
    assert st.T1s + st.T2s == pytest.approx(40000.0 * 9.8, rel=1e-15)
    assert 3.0 * (st.T1s - st.T2s) == pytest.approx(40000.0 * 9.8 * 0.06, rel=1e-12)


@pytest.mark.parametrize("e", [0.31, -0.5, 3.0, 4.0])
def test_static_sharing_rejects_eccentricities_without_a_margin(e):
    with pytest.raises(ValueError, match="geometry.e"):
        static_sharing(ms=40000.0, g=9.8, a=3.0, e=e, eta_max=0.1)


LOWERING = NOMINAL.with_direction(-1)


def test_a_lowering_trip_lengthens_the_rope_from_the_top_to_l0_with_positive_transport_velocity():
    assert (LOWERING.l_start, LOWERING.l_end, LOWERING.l_min) == (68.0, 900.0, 68.0)
    assert (NOMINAL.l_start, NOMINAL.l_end) == (900.0, 68.0)
    t = np.linspace(0.01, 83.99, 2001)
    s, sd, sdd, l, v, vdot = LOWERING.evaluate(t)
    assert np.all(v > 0) and np.all(s >= 0)
    h = 1e-4
    dl = (LOWERING.evaluate(t + h)[3] - LOWERING.evaluate(t - h)[3]) / (2 * h)
    assert np.allclose(dl, v, atol=1e-6)
    assert np.all(vdot[t < 20.0] == 0.65)
    assert np.all(vdot[t > 64.0] == -0.65)
    assert profile_state(100.0, LOWERING.as_array())[3] == pytest.approx(900.0)
    assert profile_state(-1.0, LOWERING.as_array())[3] == pytest.approx(68.0)


def test_lowering_is_hoisting_run_backwards_in_time():
    # l_down(t) = l_up(tf - t): the same shaft positions visited in reverse order, speeds mirrored
    t = np.linspace(0.0, NOMINAL.tf, 1001)
    up = NOMINAL.evaluate(NOMINAL.tf - t)
    down = LOWERING.evaluate(t)
    assert np.allclose(down[3], up[3], atol=1e-9)
    assert np.allclose(down[4], -up[4], atol=1e-9)


def test_a_hoisting_profile_packs_and_evaluates_exactly_as_the_unsigned_profile():
    prof = NOMINAL.as_array()
    assert prof.shape == (8,) and prof[6] == 1.0 and prof[7] == 900.0
    for t in (0.0, 7.3, 20.0, 41.1, 70.2, 84.0):
        s, sd, sdd, l, v, vdot = profile_state(t, prof)
        assert (l, v, vdot) == (900.0 - s, -sd, -sdd)


def test_direction_text_maps_up_and_down_and_rejects_anything_else_by_name():
    from plant_sim.model.profile import direction_from_text, direction_to_text
    assert direction_from_text("up") == 1 and direction_from_text("down") == -1
    assert direction_to_text(-1) == "down" and LOWERING.direction_text == "down"
    with pytest.raises(ValueError, match="'up'.*'down'"):
        direction_from_text("sideways")
    with pytest.raises(ValueError, match="direction"):
        HoistingProfile(l0=900.0, lift=832.0, a_h=0.65, v_max=13.0, direction=0)


def test_speed_and_acceleration_variants_keep_the_direction():
    assert LOWERING.with_v_max(11.0).direction == -1
    assert LOWERING.with_acceleration(0.5).direction == -1
