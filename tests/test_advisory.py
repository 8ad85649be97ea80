"""The pre-trip advisory: conservative predictions from the envelope table (the worst bracketing corner,
never an extrapolation), the reduced acceleration, refusals with their reasons, the table's validation,
the load estimate at rest, and the table `hoistctl envelope` writes from a grid sweep."""
from __future__ import annotations

import json
import math

import pytest

from controller.safety.advisory import AdvisoryTable, AdvisoryTableError, estimate_load_at_rest
from io_adapters.states import AdvisoryDecision, AdvisoryReason


def _table(tmp_path, Ms=None, **over):
    # Ms over (direction, e, a_h) in C order; the margin falls with e and with a_h, lowering is easier
    levels = {"direction": ["up", "down"], "e": [0.0, 0.04, 0.08], "a_h": [0.5, 0.65, 0.8]}
    if Ms is None:
        Ms = [(0.02 if d == "down" else 0.0) + 0.03 - 0.2 * e - 0.05 * (a - 0.5)
              for d in levels["direction"] for e in levels["e"] for a in levels["a_h"]]
    doc = {"schema": "hoist-advisory/1", "strategy": "BLF-MRD-FT", "config_hash": "c0ffee",
           "factors": [{"name": n, "levels": v} for n, v in levels.items()],
           "fixed": {"payload": 25000.0, "vmax": 13.0}, "Ms": Ms, **over}
    p = tmp_path / "advisory.json"
    p.write_text(json.dumps(doc))
    return AdvisoryTable.load(p)


TRIP = {"direction": "up", "payload": 25000.0, "e": 0.04, "a_h": 0.65, "vmax": 13.0}


def test_a_trip_on_grid_levels_is_predicted_by_its_own_point(tmp_path):
    t = _table(tmp_path)
    assert t.predict(TRIP) == pytest.approx(0.03 - 0.2 * 0.04 - 0.05 * 0.15)


def test_a_trip_between_levels_gets_the_worst_of_the_bracketing_corners_not_an_interpolation(tmp_path):
    t = _table(tmp_path)
    ms = t.predict({**TRIP, "e": 0.05, "a_h": 0.70})
    assert ms == pytest.approx(0.03 - 0.2 * 0.08 - 0.05 * 0.30)     # corner e = 0.08, a_h = 0.8


@pytest.mark.parametrize("change", [{"e": 0.09}, {"e": -0.01}, {"a_h": 0.85}, {"vmax": 11.0},
                                    {"payload": 0.0}, {"direction": "sideways"}])
def test_a_trip_outside_the_table_is_refused_and_never_extrapolated(tmp_path, change):
    a = _table(tmp_path).advise({**TRIP, **change}, reserve=0.005)
    assert (a.decision, a.reason) == (AdvisoryDecision.REFUSED, AdvisoryReason.OUTSIDE_TABLE)
    assert math.isnan(a.predicted_Ms) and a.a_h_permitted == 0.0


def test_a_trip_with_enough_margin_is_permitted_at_its_acceleration(tmp_path):
    a = _table(tmp_path).advise({**TRIP, "e": 0.0, "a_h": 0.8}, reserve=0.005)
    assert (a.decision, a.a_h_permitted, a.reason) == (AdvisoryDecision.PERMITTED, 0.8, AdvisoryReason.NONE)


def test_a_trip_short_of_the_reserve_is_permitted_at_the_largest_tabulated_acceleration_that_keeps_it(tmp_path):
    # e = 0.08 up: Ms = 0.014 - 0.05 (a_h - 0.5): 0.8 -> -0.001, 0.65 -> 0.0065, 0.5 -> 0.014
    a = _table(tmp_path).advise({**TRIP, "e": 0.08, "a_h": 0.8}, reserve=0.005)
    assert (a.decision, a.reason) == (AdvisoryDecision.REDUCED, AdvisoryReason.ENVELOPE)
    assert a.a_h_permitted == 0.65 and a.predicted_Ms == pytest.approx(0.0065)
    assert a.a_h_requested == 0.8


def test_a_trip_that_no_tabulated_acceleration_makes_safe_is_refused_for_the_envelope(tmp_path):
    a = _table(tmp_path).advise({**TRIP, "e": 0.08, "a_h": 0.8}, reserve=0.02)
    assert (a.decision, a.reason) == (AdvisoryDecision.REFUSED, AdvisoryReason.ENVELOPE)
    assert a.predicted_Ms == pytest.approx(-0.001)


def test_a_point_that_did_not_finish_makes_its_neighbourhood_outside_the_table(tmp_path):
    Ms = [0.05] * 18
    Ms[4] = None     # up, e = 0.04, a_h = 0.65
    t = _table(tmp_path, Ms=Ms)
    assert math.isnan(t.predict({**TRIP, "e": 0.05}))
    assert t.predict({**TRIP, "e": 0.0, "a_h": 0.5}) == 0.05


@pytest.mark.parametrize("over, words", [
    ({"schema": "x"}, "schema"),
    ({"Ms": [0.0] * 5}, "Ms has 5"),
    ({"factors": [{"name": "colour", "levels": [1]}]}, "factors[0].name"),
    ({"factors": [{"name": "e", "levels": [0.1, 0.0]}]}, "increasing"),
    ({"fixed": {}}, "missing"),
])
def test_a_bad_table_is_refused_naming_the_file_and_the_field(tmp_path, over, words):
    with pytest.raises(AdvisoryTableError, match=words.replace("[", r"\[").replace("]", r"\]")) as err:
        _table(tmp_path, **over)
    assert "advisory.json" in str(err.value)


def test_the_load_at_rest_inverts_the_static_sharing_of_the_eccentric_conveyance():
    from plant_sim.model.statics import static_sharing

    st = static_sharing(31000.0, 9.8, 3.0, -0.05, 0.1)
    ms, e = estimate_load_at_rest(st.T1s, st.T2s, 9.8, 3.0)
    assert ms == pytest.approx(31000.0, rel=1e-12) and e == pytest.approx(-0.05, rel=1e-12)
