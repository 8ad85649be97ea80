"""The safe operating envelope: the sweep file's validation, the seeded sampling, the plant-only factors,
a sweep on a 2-worker Dask LocalCluster over loopback whose records equal in-process simulations of the
same points, and the resume path (a partial sweep, a half-written file, a directory of another sweep)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from controller.config import load_config
from controller.study.envelope.evaluate import evaluate_run, point_overrides
from controller.study.envelope.points import latin_hypercube, point_values, sweep_runs
from controller.study.envelope.spec import parse_spec
from controller.study.envelope.store import RunStore
from plant_sim.config import ConfigError

SHORT_TRIP = {"profile.lift": 20.0, "profile.v_max": 2.0}


def _spec(factors, **sweep):
    return parse_spec({"sweep": {"strategies": ["UC"], **sweep}, "fixed": dict(SHORT_TRIP), "factors": factors},
                      "sweep.toml")


@pytest.mark.parametrize("doc, words", [
    ({"factors": {"ecc": [0.1]}}, ["sweep.toml", "[factors] ecc", "unknown factor"]),
    ({"factors": {"e": []}}, ["[factors] e", "empty"]),
    ({"factors": {"e": {"min": 0.1, "max": 0.05, "levels": 3}}}, ["[factors] e", "min < max"]),
    ({"factors": {"e": {"min": 0.0, "max": 0.1}}}, ["[factors] e", "levels"]),
    ({"sweep": {"sampling": "lhs"}, "factors": {"e": [0.0, 0.1]}}, ["[sweep] samples", "lhs"]),
    ({"sweep": {"strategies": ["PID"]}, "factors": {"e": [0.0]}}, ["[sweep] strategies", "BLF-MRD-FT"]),
    ({"sweep": {"sampling": "random"}, "factors": {"e": [0.0]}}, ["[sweep] sampling", "grid, lhs"]),
    ({"factors": {"e": [0.0, "x"]}}, ["[factors] e", "all numbers or all text"]),
    ({"extra": {}, "factors": {"e": [0.0]}}, ["unknown table"]),
])
def test_a_bad_sweep_file_is_refused_naming_the_file_table_and_key(doc, words):
    with pytest.raises(ConfigError) as err:
        parse_spec(doc, "sweep.toml")
    for w in words:
        assert w in str(err.value)


def test_a_latin_hypercube_puts_one_point_in_every_stratum_of_every_dimension():
    u = latin_hypercube(17, 3, np.random.default_rng(5))
    for j in range(3):
        assert sorted(np.floor(u[:, j] * 17).astype(int)) == list(range(17))


def test_the_same_seed_gives_the_same_points_and_another_seed_other_points():
    doc = {"sweep": {"sampling": "lhs", "samples": 6, "seed": 11}, "factors": {
        "e": {"min": 0.0, "max": 0.08}, "a_h": {"min": 0.5, "max": 0.9}, "direction": ["up", "down"]}}
    a, b = point_values(parse_spec(doc)), point_values(parse_spec(doc))
    doc["sweep"]["seed"] = 12
    c = point_values(parse_spec(doc))
    assert a == b and a != c
    assert len(a) == 12 and {p["direction"] for p in a} == {"up", "down"}
    assert all(0.0 <= p["e"] <= 0.08 and 0.5 <= p["a_h"] <= 0.9 for p in a)


def test_run_ids_change_with_the_configuration_so_a_resume_never_mixes_two_configurations():
    spec = _spec({"e": [0.02, 0.06]})
    a = [r.run_id for r in sweep_runs(spec, "cfgA", "cfgA")]
    b = [r.run_id for r in sweep_runs(spec, "cfgB", "cfgA")]
    assert len(set(a)) == 2 and not set(a) & set(b)


def test_a_plant_side_factor_changes_only_the_plant_and_a_scale_multiplies_the_configured_value():
    cfg = load_config()
    spec = _spec({"e": [0.05], "mrd_scale": [1.2], "driver_tau_scale": [2.0]})
    ctrl, plant = point_overrides(spec, {"e": 0.05, "mrd_scale": 1.2, "driver_tau_scale": 2.0},
                                  cfg.as_dict(), cfg.as_dict())
    assert ctrl["conveyance.e"] == plant["conveyance.e"] == 0.05
    assert "mrd.dm1" not in ctrl and "actuator.tau1" not in ctrl
    assert plant["mrd.dm1"] == pytest.approx(1.2 * cfg["mrd"]["dm1"])
    assert plant["actuator.tau2"] == pytest.approx(2.0 * cfg["actuator"]["tau2"])


def test_an_infeasible_point_is_recorded_with_its_error_and_the_sweep_goes_on():
    cfg = load_config()
    spec = _spec({"vmax": [40.0]})
    run = sweep_runs(spec, cfg.hash, cfg.hash)[0]
    rec = evaluate_run(run, spec, cfg.as_dict(), cfg.as_dict())
    assert "v_max" in rec["error"] and math.isnan(rec["J_eta_max"])


def test_a_two_worker_local_cluster_sweep_matches_in_process_runs_and_resumes_after_a_partial_run(tmp_path):
    from controller.study.envelope.run import dask_client, run_envelope

    cfg = load_config()
    spec = _spec({"e": [0.02, 0.08], "a_h": [0.5, 0.9]})
    values = cfg.as_dict()
    runs = sweep_runs(spec, cfg.hash, cfg.hash)
    # the reference: two points simulated here, in this process (this also compiles the kernels once)
    reference = {r.run_id: evaluate_run(r, spec, values, values) for r in (runs[0], runs[3])}
    out = tmp_path / "env"
    with dask_client(None, 2) as client:
        first = run_envelope(spec, values, values, cfg.hash, cfg.hash, out, limit=2, client=client)
        assert (first["ran"], first["skipped"], first["workers"]) == (2, 0, 2)
        assert all(w["host"] == "127.0.0.1" for w in client.scheduler_info()["workers"].values())
        # a kill while a file was being written leaves only its temporary name: it does not count as done
        (out / "runs" / f"{runs[3].run_id}.parquet.tmp").write_bytes(b"torn")
        second = run_envelope(spec, values, values, cfg.hash, cfg.hash, out, client=client)
    assert (second["ran"], second["skipped"], second["errors"]) == (2, 2, 0)
    store = RunStore(out, __import__("json").loads((out / "manifest.json").read_text()))
    table = store.table()
    assert table.num_rows == 4 and sorted(store.done()) == sorted(r.run_id for r in runs)
    rows = {rid: i for i, rid in enumerate(table.column("run_id").to_pylist())}
    for rid, ref in reference.items():
        assert table.column("J_eta_max")[rows[rid]].as_py() == pytest.approx(ref["J_eta_max"], rel=1e-12)
        assert table.column("dT_max_kN_deceleration")[rows[rid]].as_py() == pytest.approx(
            ref["dT_max_kN_deceleration"], rel=1e-12)
    j = dict(zip(table.column("f_a_h").to_pylist(), table.column("J_eta_max").to_pylist()))
    assert j[0.9] > j[0.5]     # a harder acceleration, a larger imbalance
    # the service's advisory table from the same sweep: the margins of every grid point, trip factors not
    # swept fixed at the configuration's values, and its predictions equal to the simulated margins
    from controller.safety.advisory import AdvisoryTable
    from controller.study.envelope.advisory_export import advisory_table, write_advisory_table

    doc = advisory_table(table, spec, cfg, "UC")
    assert [f["name"] for f in doc["factors"]] == ["e", "a_h"] and doc["fixed"]["vmax"] == 2.0
    adv = AdvisoryTable.load(write_advisory_table(tmp_path / "advisory.json", doc))
    trip = {"direction": cfg["profile"]["direction"], "e": 0.08, "a_h": 0.9, "vmax": 2.0,
            **({"payload": doc["fixed"]["payload"]} if "payload" in doc["fixed"] else {})}
    k = next(i for i in range(4) if table.column("f_e")[i].as_py() == 0.08 and table.column("f_a_h")[i].as_py() == 0.9)
    assert adv.predict(trip) == pytest.approx(cfg["safety"]["eta_max"] - table.column("J_eta_max")[k].as_py())
    third = run_envelope(spec, values, values, cfg.hash, cfg.hash, out, workers=2)
    assert (third["ran"], third["workers"]) == (0, 0)      # nothing left: no cluster is even started


def test_a_directory_of_another_sweep_is_refused_naming_what_differs(tmp_path):
    RunStore(tmp_path, {"spec": "a", "config_hash": "x", "plant_config_hash": "x", "runs": 4})
    with pytest.raises(ConfigError, match="config_hash"):
        RunStore(tmp_path, {"spec": "a", "config_hash": "y", "plant_config_hash": "x", "runs": 4})


def test_hoistctl_envelope_refuses_a_bad_scheduler_address_and_an_unknown_factor_with_status_2(tmp_path, capsys):
    from controller.cli import main

    spec = tmp_path / "s.toml"
    spec.write_text('[factors]\ne = [0.0]\n')
    assert main(["envelope", "--spec", str(spec), "--out", str(tmp_path / "o"), "--scheduler", "10.0.0.1"]) == 2
    assert "--scheduler" in capsys.readouterr().err
    spec.write_text('[factors]\n"conveyance.colour" = [1.0]\n')
    assert main(["envelope", "--spec", str(spec), "--out", str(tmp_path / "o")]) == 2
    assert "conveyance.colour" in capsys.readouterr().err
