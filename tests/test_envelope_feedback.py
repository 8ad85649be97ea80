"""The envelope with the observer in the loop: an observer point is the service's loop (noisy sensors ->
Kalman observer -> law), seeded by the point's seed, so it differs from the full-state run of the same
values and reproduces from its record; the feedback kind is part of every run's identity, of the rows, the
manifest, the summary and the advisory table, and a directory never mixes the two kinds."""
from __future__ import annotations

import json
from dataclasses import replace

import pytest

from controller.config import load_config
from controller.safety.advisory import AdvisoryTable
from controller.study.envelope.advisory_export import advisory_table, write_advisory_table
from controller.study.envelope.evaluate import evaluate_run
from controller.study.envelope.points import sweep_runs
from controller.study.envelope.spec import parse_spec
from controller.study.envelope.store import RunStore
from plant_sim.config import ConfigError

SHORT_TRIP = {"profile.lift": 10.0, "profile.v_max": 2.0}


def _spec(feedback=None):
    sweep = {"strategies": ["BLF-MRD-FT"], **({"feedback": feedback} if feedback else {})}
    return parse_spec({"sweep": sweep, "fixed": dict(SHORT_TRIP), "factors": {"e": [0.08], "a_h": [0.8]}},
                      "sweep.toml")


def test_a_sweep_runs_the_observer_unless_the_spec_asks_for_full_state_and_a_bad_kind_is_refused():
    assert _spec().feedback == "observer" and _spec("full-state").feedback == "full-state"
    with pytest.raises(ConfigError, match=r"sweep\.toml: \[sweep\] feedback = 'kalman': allowed observer, full-state"):
        _spec("kalman")


def test_an_observer_run_and_a_full_state_run_of_the_same_values_never_share_an_id():
    cfg = load_config()
    obs = sweep_runs(_spec("observer"), cfg.hash, cfg.hash)
    full = sweep_runs(_spec("full-state"), cfg.hash, cfg.hash)
    assert [r.values for r in obs] == [r.values for r in full]
    assert not {r.run_id for r in obs} & {r.run_id for r in full}


def test_an_observer_point_differs_from_full_state_reproduces_from_its_seed_and_a_local_cluster_sweep_records_its_kind(
        tmp_path):
    from controller.study.envelope.run import dask_client, run_envelope

    cfg = load_config()
    values = cfg.as_dict()
    spec_obs, spec_full = _spec("observer"), _spec("full-state")
    run = sweep_runs(spec_obs, cfg.hash, cfg.hash)[0]
    obs = evaluate_run(run, spec_obs, values, values)
    full = evaluate_run(run, spec_full, values, values)
    other_draw = evaluate_run(replace(run, seed=run.seed + 1), spec_obs, values, values)
    assert obs["error"] == full["error"] == other_draw["error"] == ""
    assert (obs["feedback"], full["feedback"]) == ("observer", "full-state")
    # the observer's loop is another loop (sampled, delayed, estimated), and its noise draw is the point's
    assert abs(obs["J_eta_max"] - full["J_eta_max"]) > 1e-4
    assert obs["J_eta_max"] != other_draw["J_eta_max"]
    out = tmp_path / "env"
    with dask_client(None, 2) as client:
        info = run_envelope(spec_obs, values, values, cfg.hash, cfg.hash, out, client=client)
        assert (info["ran"], info["errors"], info["workers"], info["feedback"]) == (1, 0, 2, "observer")
        # the same directory with the other kind is another sweep: refused, naming the feedback
        with pytest.raises(ConfigError, match="feedback"):
            run_envelope(spec_full, values, values, cfg.hash, cfg.hash, out, client=client)
    store = RunStore(out, json.loads((out / "manifest.json").read_text()))
    table = store.table()
    assert set(table.column("feedback").to_pylist()) == {"observer"}
    k = table.column("run_id").to_pylist().index(run.run_id)
    # a worker process, the same seed: the same run to the last bit
    assert table.column("J_eta_max")[k].as_py() == obs["J_eta_max"]
    assert table.column("seed")[k].as_py() == run.seed
    doc = advisory_table(table, spec_obs, cfg, "BLF-MRD-FT")
    assert doc["feedback"] == "observer"
    assert AdvisoryTable.load(write_advisory_table(tmp_path / "a.json", doc)).feedback == "observer"
    # the header is the runs' kind, never a label: observer rows do not make a "full-state" table
    with pytest.raises(ValueError, match="feedback"):
        advisory_table(table, spec_full, cfg, "BLF-MRD-FT")
    doc_full = advisory_table(table.slice(0, 0), spec_full, cfg, "BLF-MRD-FT")
    assert AdvisoryTable.load(write_advisory_table(tmp_path / "f.json", doc_full)).feedback == "full-state"
