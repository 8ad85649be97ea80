import json
import subprocess
import sys
from pathlib import Path

import pytest

from controller.cli import main

ROOT = Path(__file__).resolve().parent.parent
RUN_KEYS = {"J_eta_max", "Ms", "Tv_s", "J_eta_tilde_rms", "J_dT_max_kN", "J_dT_rms_kN", "stages", "wall_s"}


def hoistctl(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "controller.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


def test_simulate_json_prints_the_run_indices_with_the_schema_keys():
    r = hoistctl("simulate", "--case", "nominal", "--strategy", "UC", "--disturbance", "paper-fit", "--json")
    assert r.returncode == 0, r.stderr
    run = json.loads(r.stdout)
    assert RUN_KEYS <= set(run)
    assert set(run["stages"]) == {"acceleration", "constant", "deceleration"}
    # the paper-calibrated uncontrolled hoist violates the limit (docs/method.md §9; the design basis's
    # nominal uncontrolled trip keeps it, docs/disturbance-model.md)
    assert run["J_eta_max"] > 0.1


def test_simulate_out_writes_results_timeseries_and_plots(tmp_path):
    rc = main(["simulate", "--case", "a_0.80", "--strategy", "OPD", "--dt", "4e-4", "--out", str(tmp_path)])
    assert rc == 0
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["schema"] == "hoist-results/1" and len(doc["config_hash"]) == 16
    assert RUN_KEYS <= set(doc["runs"]["a_0.80/OPD"])
    csv = (tmp_path / "timeseries_a_0.80_OPD.csv").read_text().splitlines()
    assert csv[0].startswith("t [s],l [m],T1 [N]")
    assert len(csv) > 1000
    for png in ("tensions.png", "eta.png", "dTd.png"):
        assert (tmp_path / "plots_a_0.80_OPD" / png).stat().st_size > 10_000


@pytest.mark.parametrize("args,needle", [
    (["simulate", "--case", "e_0.5"], "conveyance.e = 0.5 m gives |eta_s|"),
    (["simulate", "--case", "q_1"], "expected 'nominal' or <factor>_<value>"),
    (["simulate", "--dt", "0.01"], "model.dt = 0.01 s too large"),
    (["simulate", "--dt", "-1"], "--dt = -1.0: must be > 0"),
    (["simulate", "--modes", "0"], "model.N = 0"),
    (["study", "output-feedback", "--jobs", "0"], "--jobs = 0: must be >= 1"),
    (["reproduce", "--jobs", "-1"], "--jobs = -1: must be >= 1"),
])
def test_bad_arguments_fail_with_status_2_naming_the_field_and_range(args, needle, capsys):
    assert main(args) == 2
    assert needle in capsys.readouterr().err


def test_a_broken_config_file_is_rejected_before_simulating(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "config" / "hoist.toml").read_text().replace(
        'ms = { value = 40000.0, unit = "kg"', 'ms = { value = -5.0, unit = "kg"'))
    assert main(["simulate", "--config", str(bad)]) == 2
    assert "conveyance.ms = -5.0 kg: allowed range (0, " in capsys.readouterr().err


@pytest.fixture(scope="module")
def validate_report():
    r = hoistctl("validate-model", "--json", timeout=600)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_validate_model_reports_every_figure_and_meets_the_targets(validate_report):
    v = validate_report
    assert len(v["modal_freq_rel_err"]) == 3 and max(v["modal_freq_rel_err"]) < 5e-3
    assert v["fd_reference_rel_err"] < 0.02
    assert v["energy_rel_drift"] < 1e-6
    assert v["dt_halving_rel_change"]["J_eta_max"] < 3e-3 and v["dt_halving_rel_change"]["J_dT_rms"] < 3e-3
    assert set(v["modal_convergence"]) == {"N2", "N4", "N6"}
    assert v["static_rel_err"] == 0.0


def test_reproduce_quick_writes_results_report_and_figures(tmp_path):
    r = hoistctl("reproduce", "--quick", "--out", str(tmp_path), "--jobs", "2", "--matrix-sets", "paper-fit",
                 timeout=600)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["schema"] == "hoist-results/1"
    for s in ("UC", "OPD", "SMC-MRD", "BLF-MRD", "BLF-MRD-FT"):
        assert f"nominal/{s}" in doc["runs"]
    a = doc["runs"]["nominal/BLF-MRD-FT"]["actuator"]
    assert {"Rp_pct", "Ms_p", "I_max_A", "I_rms_A", "I_rmse_A", "sat_pct", "proj_peak_kN", "proj_rms_kN",
            "dF_err_peak_kN", "dF_rmse_kN"} <= set(a)
    assert doc["gT"]["all_negative"] is True
    cell = doc["matrix"]["paper-fit"]["runs"]["BLF-MRD-FT"]
    assert cell["J_eta_max"] == doc["runs"]["nominal/BLF-MRD-FT"]["J_eta_max"]
    assert isinstance(cell["worst"]["actuator_bound"], bool) and 0 <= cell["demand_outside_pct"] <= 100
    assert {"actuator_bound_at_worst", "ties", "best"} <= set(doc["matrix"]["paper-fit"]["summary"])
    report = (tmp_path / "report.md").read_text()
    assert "Nominal comparison" in report and "paper (published)" in report and "Disturbance sets x strategies" in report
    assert (tmp_path / "figures" / "fig03_eta_margin_dTd.png").stat().st_size > 10_000


def test_check_config_prints_every_field_and_the_hash(capsys):
    assert main(["check-config"]) == 0
    out = capsys.readouterr().out
    assert "valid; hash" in out and "[service]" in out and "control_rate_hz" in out


SUBCOMMANDS = ("simulate", "opd-search", "passive", "calibrate", "bound", "reproduce", "demo", "plant", "replay", "run",
               "monitor", "record", "plot", "foxglove", "opcua", "bus-load", "check-config", "study", "soak", "events",
               "ack", "validate-model", "envelope")


def _subparsers():
    from controller.cli import build_parser

    parser = build_parser()
    return next(a for a in parser._actions if a.dest == "command").choices


def test_hoistctl_offers_every_subcommand_in_the_documented_order():
    assert tuple(_subparsers()) == SUBCOMMANDS


def test_the_cli_docstring_has_one_line_for_every_subcommand():
    import controller.cli

    lines = controller.cli.__doc__.splitlines()
    for name in SUBCOMMANDS:
        assert sum(1 for line in lines if line.split()[:1] == [name]) == 1, name


def test_every_subcommand_handler_lives_beside_the_code_it_runs():
    owner = {name: sp.get_default("func").__module__ for name, sp in _subparsers().items()}
    assert {owner[n] for n in ("run", "check-config", "bus-load")} == {"controller.service.commands"}
    assert {owner[n] for n in ("monitor", "record", "plot", "events", "ack")} == {"controller.ops.commands"}
    assert owner["foxglove"] == "controller.ops.foxglove_command"
    assert owner["opcua"] == "controller.ops.opcua_command"
    assert {owner[n] for n in ("reproduce", "study", "simulate", "opd-search", "calibrate",
                               "validate-model")} == {"controller.study.commands"}
    assert {owner[n] for n in ("demo", "soak")} == {"controller.bench.commands"}
    assert owner["plant"] == "controller.bench.plant_command"
    assert owner["bound"] == "controller.study.bound_command"
    assert owner["replay"] == "controller.bench.replay_command"


FORBIDDEN_IN_RT_PATH = ("controller.study", "controller.ops", "controller.bench", "controller.cli", "matplotlib",
                        "rich", "scipy.optimize")


def _imported_after(code: str) -> list[str]:
    probe = code + "\nimport sys, json\nprint(json.dumps(sorted(sys.modules)))"
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_the_service_commands_import_nothing_from_the_offline_and_operator_layers():
    mods = _imported_after("import controller.service.commands")
    assert [m for m in mods if m.startswith(FORBIDDEN_IN_RT_PATH)] == []


def test_parsing_hoistctl_run_loads_no_simulator_plotting_or_telemetry_library():
    mods = _imported_after("from controller.cli import build_parser\nbuild_parser().parse_args(['run'])")
    heavy = ("numpy", "scipy", "numba", "matplotlib", "rich", "zenoh", "can", "mcap")
    assert [m for m in mods if m.split(".")[0] in heavy] == []


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_every_subcommand_prints_its_help_and_exits_0(name, capsys):
    with pytest.raises(SystemExit) as done:
        main([name, "--help"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: hoistctl {name} ")


def test_simulate_direction_down_runs_a_lowering_trip_and_names_it_in_the_json_and_results(tmp_path, capsys):
    rc = main(["simulate", "--strategy", "UC", "--direction", "down", "--dt", "4e-4", "--json", "--out", str(tmp_path)])
    assert rc == 0
    run = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert run["direction"] == "down" and RUN_KEYS <= set(run)
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["direction"] == "down" and doc["runs"]["nominal/UC"]["direction"] == "down"
    rows = (tmp_path / "timeseries_nominal_UC.csv").read_text().splitlines()
    l_first, l_last = float(rows[1].split(",")[1]), float(rows[-1].split(",")[1])
    assert (l_first, l_last) == (pytest.approx(68.0), pytest.approx(900.0))


def test_a_direction_other_than_up_or_down_is_refused_by_the_flag_and_by_the_config():
    from plant_sim.config import ConfigError
    from controller.config import load_config

    with pytest.raises(SystemExit) as e:
        main(["simulate", "--direction", "sideways"])
    assert e.value.code == 2
    with pytest.raises(ConfigError, match="profile.direction = 'sideways': allowed up, down"):
        load_config().with_overrides({"profile.direction": "sideways"})
