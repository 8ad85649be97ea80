"""`hoistctl plot`: a synthetic recording written with the recorder's own MCAP writer (one trapezoidal
trip, a 100 Hz bang-bang current, two interlock transitions, an event-log start record), plotted; and
the data preparation (trip axis, stages, envelope, marker labels, footer) on known inputs."""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from io_adapters.telemetry import STATE_FIELDS, encode_state
from io_adapters.telemetry.codec import encode_event

from controller.ops import plot_data as pdata
from controller.ops.plot_recording import plot_recording, prepare, read_recording
from controller.ops.recorder import McapSink

RATE = 100.0          # Hz
T_SERVICE0 = 100.0    # service clock at the first sample [s]
REST = 2.0            # s at rest before and after the trip
A, V, T_CONST = 1.0, 5.0, 10.0   # m/s^2, m/s, s  ->  stages 0..5, 5..15, 15..20 s of trip time
L0 = 500.0
STARTED = 1797500000.0           # 2026-12-17 09:33:20 UTC
PNG = b"\x89PNG\r\n\x1a\n"


def trapezoid_s(tt: np.ndarray) -> np.ndarray:
    """Hoisted distance of the trapezoidal profile at trip time tt."""
    t1, t2, tf = V / A, V / A + T_CONST, 2 * V / A + T_CONST
    tt = np.clip(tt, 0.0, tf)
    return np.where(tt < t1, 0.5 * A * tt ** 2,
                    np.where(tt < t2, 0.5 * A * t1 ** 2 + V * (tt - t1),
                             0.5 * A * t1 ** 2 + V * T_CONST + V * (tt - t2) - 0.5 * A * (tt - t2) ** 2))


def synthetic_records(n_trip_s: float = 20.0) -> list[dict]:
    n = int((n_trip_s + 2 * REST) * RATE)
    out = []
    for k in range(n):
        trip = k / RATE - REST
        ilk, reason = (0, 0)
        if 8.0 <= trip < 9.0:
            ilk, reason = 1, 1          # WARN margin_low
        elif 9.0 <= trip < 15.0:
            ilk, reason = 2, 2          # TRIP eta_limit
        d = {f: 0.0 for f in STATE_FIELDS}
        d.update(seq=k, t=T_SERVICE0 + k / RATE, l=round(L0 - float(trapezoid_s(np.array(trip))), 3),
                 T1=1.0e5 + 10 * k, T2=1.0e5, eta=0.02 * np.sin(trip), eta_max=0.1, eta_tilde=0.01,
                 I1_cmd=2.0 * (k % 2), I2_cmd=1.0, I1_meas=1.5 * (k % 2), I2_meas=0.9,
                 Fd_nom=1e3, Fd_projected=900.0, Dmin=-2e3, Dmax=2e3,
                 interlock_state=ilk, interlock_reason=reason, cycle=k)
        out.append(d)
    return out


def write_recording(path, records, events=(), alive=(True,), meta=None):
    keys = SimpleNamespace(key_state="hoist/@v1/s1/u1/telemetry/state", key_events="hoist/@v1/s1/u1/telemetry/events",
                           key_alive="hoist/@v1/s1/u1/telemetry/alive")
    sink = McapSink(path, keys, meta if meta is not None else
                    {"site": "s1", "unit": "u1", "started_unix_s": f"{STARTED:.3f}", "tool": "hoistctl record"})
    rx0 = int(STARTED * 1e9)
    for a in alive[:1]:
        sink.write(("alive", rx0, json.dumps({"alive": a}).encode(), 0))
    for r in records:
        rx = rx0 + int((r["t"] - T_SERVICE0 + 0.5) * 1e9)      # received 0.5 s after the service clock
        sink.write(("state", rx, encode_state(r), r["seq"]))
    for i, (t_service, kind, fields) in enumerate(events):
        rx = rx0 + int((t_service - T_SERVICE0 + 0.5) * 1e9)
        sink.write(("event", rx, encode_event(i + 1, t_service, kind, fields), i + 1))
    sink.close()
    return path


EVENTS = ((T_SERVICE0, "start", {"state": "OK", "reason": "none", "config_hash": "abc123def"}),
          (T_SERVICE0 + REST + 9.0, "interlock", {"frm": "WARN", "to": "TRIP", "reason": "eta_limit"}))


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return write_recording(tmp_path_factory.mktemp("rec") / "trip.mcap", synthetic_records(), EVENTS)


def test_plot_writes_the_five_pngs_of_a_synthetic_trip(recording, tmp_path):
    doc = plot_recording(recording, tmp_path / "plots")
    names = sorted(p.rsplit("/", 1)[-1] for p in doc["files"])
    assert names == ["currents.png", "eta.png", "forces.png", "interlock.png", "tensions.png"]
    for p in doc["files"]:
        with open(p, "rb") as f:
            assert f.read(8) == PNG
    assert doc["samples"] == len(synthetic_records()) and doc["stages"] == 3 and doc["interlock_transitions"] == 3


def test_the_figures_run_on_trip_time_with_the_three_stages_and_labelled_transitions(recording):
    prep = prepare(read_recording(recording))
    assert prep["x"][0] == pytest.approx(-REST, abs=0.02)     # 0 = start of the acceleration
    assert [s[2] for s in prep["stages"]] == list(pdata.STAGES)
    for (a, b, _), (wa, wb) in zip(prep["stages"], ((0, 5), (5, 15), (15, 20))):
        assert a == pytest.approx(wa, abs=0.02) and b == pytest.approx(wb, abs=0.02)
    assert [lbl for _, lbl in prep["markers"]] == ["WARN: margin_low", "TRIP: eta_limit", "OK"]
    assert [m for m, _ in prep["markers"]] == pytest.approx([8.0, 9.0, 15.0], abs=0.02)
    assert [lbl for _, lbl in prep["events"]] == ["start OK", "interlock TRIP (eta_limit)"]
    assert prep["events"][1][0] == pytest.approx(9.0, abs=0.02)   # receive time mapped onto trip time


def test_the_footer_names_site_unit_date_and_the_recorded_configuration_hash(recording, tmp_path):
    prep = prepare(read_recording(recording))
    assert prep["footer"] == "site s1 | unit u1 | recorded 2026-12-17 09:33 UTC | config hash abc123def"
    bare = write_recording(tmp_path / "bare.mcap", synthetic_records(1.0), meta={})
    assert prepare(read_recording(bare))["footer"] == (
        "site not recorded | unit not recorded | recorded 2026-12-17 09:33 UTC | config hash not recorded")


def test_a_restarted_service_continues_on_trip_time_with_the_gone_span_between_the_runs(tmp_path):
    keys = SimpleNamespace(key_state="s", key_events="e", key_alive="a")
    sink = McapSink(tmp_path / "restart.mcap", keys, {"site": "s1", "unit": "u1"})
    rx0 = int(STARTED * 1e9)
    for run, (t_first, rx_first) in enumerate(((T_SERVICE0, 0.0), (0.0, 13.0))):   # run 2: clock and seq from 0
        sink.write(("alive", rx0 + int(rx_first * 1e9), b'{"alive": true}', 0))
        for k in range(1001):
            r = {f: 0.0 for f in STATE_FIELDS}
            r.update(seq=k, t=t_first + k / RATE, l=L0, eta_max=0.1)
            sink.write(("state", rx0 + int((rx_first + k / RATE) * 1e9), encode_state(r), k))
        if run == 0:
            sink.write(("alive", rx0 + int(10.5e9), b'{"alive": false}', 0))
    sink.close()
    prep = prepare(read_recording(tmp_path / "restart.mcap"))
    x = prep["x"]
    assert np.all(np.diff(x) > 0) and x[1000] == pytest.approx(10.0) and x[1001] == pytest.approx(13.0)
    assert prep["gone"] == [pytest.approx((10.5, 13.0))]
    assert prep["stages"] == [] and prep["footer"].startswith("site s1 | unit u1 |")


def test_a_file_that_is_not_an_mcap_recording_is_refused_by_name(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not mcap at all")
    with pytest.raises(ValueError, match="x.mcap: not a readable MCAP recording"):
        read_recording(bad)
    with pytest.raises(ValueError, match="no such recording"):
        read_recording(tmp_path / "missing.mcap")


def test_the_envelope_of_a_bang_bang_signal_is_its_band_per_bin_and_gaps_stay_empty():
    x = np.arange(10_000) * 0.002
    y = (np.arange(10_000) % 2) * 3.0
    keep = (x < 8.0) | (x >= 12.0)            # no samples for 4 s
    env = pdata.envelope(x[keep], y[keep], bins=100)
    full = np.isfinite(env["min"])
    assert len(env["x"]) == 100 and 19 <= (~full).sum() <= 20     # the 4 s gap holds 20 bins of 0.2 s
    assert np.all(env["min"][full] == 0.0) and np.all(env["max"][full] == 3.0)
    assert np.allclose(env["mean"][full], 1.5, atol=0.1)
    assert np.all((env["x"][~full] > 8.0) & (env["x"][~full] < 12.0))


def test_a_short_signal_is_not_decimated():
    x, y = np.arange(50.0), np.arange(50.0) ** 2
    env = pdata.envelope(x, y, bins=100)
    assert env["x"] is x or np.array_equal(env["x"], x)
    assert np.array_equal(env["min"], y) and np.array_equal(env["max"], y)


def test_two_trips_give_two_sets_of_stages_with_rests_between():
    x = np.arange(0, 60, 0.01)
    s = trapezoid_s(x - 2.0) + trapezoid_s(x - 32.0)
    spans = pdata.stage_spans(x, L0 - s)
    assert [n for _, _, n in spans] == list(pdata.STAGES) * 2
    want = [2, 7, 17, 22, 32, 37, 47, 52]
    got = [spans[0][0]] + [b for _, b, _ in spans[:3]] + [spans[3][0]] + [b for _, b, _ in spans[3:]]
    assert got == pytest.approx(want, abs=0.02)      # the ramps extended to 0 and to the peak: exact


def test_the_thresholds_alone_would_cut_the_ramps_short_and_the_extension_restores_them():
    x = np.arange(0, 25, 0.01)
    spans = pdata.stage_spans(x, L0 - trapezoid_s(x - 1.0))
    speed = pdata.hoisting_speed(x, L0 - trapezoid_s(x - 1.0))
    moving = x[speed > pdata.REST_FRAC * speed.max()]
    assert moving[0] > 1.05                          # the rest threshold alone starts 2 % of t1 late
    assert spans[0][0] == pytest.approx(1.0, abs=0.01) and spans[-1][1] == pytest.approx(21.0, abs=0.01)


def test_a_hoist_at_rest_has_no_stages():
    x = np.arange(0, 10, 0.01)
    assert pdata.stage_spans(x, np.full_like(x, L0) + 1e-4 * np.sin(x)) == []


def test_the_trip_axis_continues_a_restarted_service_by_the_receive_gap():
    t = np.concatenate([np.arange(0, 10.5, 0.5), np.arange(0, 5.5, 0.5)])
    seq = np.concatenate([np.arange(21), np.arange(11)])
    rx = np.concatenate([np.arange(0, 10.5, 0.5) + 1.0, np.arange(0, 5.5, 0.5) + 14.0])
    l = np.full(len(t), L0)
    assert pdata.service_runs(t, seq) == [(0, 21), (21, 32)]
    x = pdata.trip_axis(t, rx, seq, l)                 # never moves: 0 = first sample
    assert x[20] == 10.0 and x[21] == 13.0 and x[-1] == 18.0
    l_moving = l.copy()
    l_moving[6:] -= 1.0                                 # starts moving after sample 5
    assert pdata.trip_axis(t, rx, seq, l_moving)[5] == 0.0


def test_transition_markers_name_state_and_reason_and_mark_a_recording_that_starts_tripped():
    x = np.arange(6.0)
    state = np.array([2, 2, 0, 1, 1, 3])
    reason = np.array([2, 2, 0, 1, 99, 5])
    assert pdata.transition_markers(x, state, reason) == [
        (0.0, "TRIP: eta_limit"), (2.0, "OK"), (3.0, "WARN: margin_low"), (4.0, "WARN: reason 99"),
        (5.0, "FAULT: internal")]
    assert pdata.transition_markers(x, np.zeros(6), np.zeros(6)) == []


def test_markers_closer_than_the_gap_share_one_label_at_the_first():
    markers = [(0.0, "FAULT: startup"), (0.01, "OK"), (0.05, "FAULT: overrun_burst"), (5.0, "OK")]
    assert pdata.group_markers(markers, min_gap=0.1) == [(0.0, "FAULT: startup -> OK -> FAULT: overrun_burst"),
                                                         (5.0, "OK")]
    many = [(0.01 * i, f"m{i}") for i in range(5)]
    assert pdata.group_markers(many, min_gap=0.1, max_labels=3) == [(0.0, "m0 -> m1 -> m2 (+2)")]


def test_event_labels_show_kind_target_state_and_reason():
    assert pdata.event_label({"kind": "interlock", "frm": "OK", "to": "TRIP", "reason": "eta_limit"}) == \
        "interlock TRIP (eta_limit)"
    assert pdata.event_label({"kind": "transition", "state": "WARN", "reason": "margin_low"}) == \
        "transition WARN (margin_low)"
    assert pdata.event_label({"kind": "service_stopping"}) == "service_stopping"
