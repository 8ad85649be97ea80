"""The simulated plant's own configuration (`--plant-config`, docs/plant-config.md): plant sections laid over
the controller's `--config` for the plant only, controller-only sections refused by name, per-rope values,
and a closed loop whose controller keeps the `--config` model while the plant runs the plant's."""
import numpy as np
import pytest

from controller.cli import build_parser, main
from controller.commands import config_ids, load_configs_args
from controller.config import DEFAULT_CONFIG_PATH, ConfigError, load_config, load_plant_config
from plant_sim.model import galerkin as gk
from plant_sim.model.disturbances import disturbance_state
from plant_sim.model.driver import driver_step
from plant_sim.model.mrd import N_MRD_PARAMS
from plant_sim.model.profile import profile_state
from plant_sim.sim.engine import Plant

#: the force-scale coefficients of Eq. 23: x1.2 makes the damper force 20 % larger at every current and rate
FORCE_SCALE = ("dm0", "dm1", "dm2", "cm0", "cm4", "fm0")
SIMULATING_COMMANDS = ("simulate", "study", "demo", "plant", "soak", "envelope")


def _entry(value, unit: str) -> str:
    v = "[" + ", ".join(repr(x) for x in value) + "]" if isinstance(value, (list, tuple)) else repr(value)
    return f'{{ value = {v}, unit = "{unit}", source = "test" }}'


def _plant_file(tmp_path, sections: dict, name: str = "plant.toml"):
    """A plant file from {section: {key: (value, unit)}}."""
    lines = []
    for section, fields in sections.items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {_entry(v, u)}" for k, (v, u) in fields.items()]
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def _mismatch_file(tmp_path, cfg):
    """The plant of the mismatch runs: MRD force x1.2, driver tau x2."""
    units = {k: cfg.schema["mrd"][k].unit for k in FORCE_SCALE}
    mrd = {k: (cfg["mrd"][k] * 1.2, units[k]) for k in FORCE_SCALE}
    a = cfg["actuator"]
    return _plant_file(tmp_path, {"mrd": mrd, "actuator": {"tau1": (2 * a["tau1"], "s"), "tau2": (2 * a["tau2"], "s")}})


@pytest.mark.parametrize("section, key, value, unit", [
    ("blf", "c1", 0.5, "1/s"), ("observer", "q_acc", 1e-3, "m^2/s^3"), ("interlock", "slack_rope", 1e4, "N"),
    ("service", "control_rate_hz", 250.0, "Hz"), ("model", "dt", 1e-4, "s"), ("safety", "eta_max", 0.2, "1")])
def test_a_plant_config_with_a_controller_only_section_is_refused_naming_the_section(tmp_path, section, key, value,
                                                                                    unit):
    p = _plant_file(tmp_path, {"mrd": {"dm1": (8000.0, "N/A")}, section: {key: (value, unit)}})
    with pytest.raises(ConfigError, match=rf"\[{section}\].*stays in --config"):
        load_plant_config(p, load_config())


def test_a_controller_only_field_of_a_plant_section_is_refused_naming_the_field(tmp_path):
    p = _plant_file(tmp_path, {"actuator": {"tau1": (0.08, "s"), "wc": (100.0, "N/A")}})
    with pytest.raises(ConfigError, match=r"actuator\.wc is the controller's allocation weight"):
        load_plant_config(p, load_config())


def test_hoistctl_simulate_refuses_a_plant_config_with_a_control_law_section_with_one_line_naming_it(tmp_path,
                                                                                                   capsys):
    p = _plant_file(tmp_path, {"blf": {"c1": (0.5, "1/s")}})
    assert main(["simulate", "--plant-config", str(p)]) == 2
    err = capsys.readouterr().err
    assert "[blf]" in err and str(p) in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("command", SIMULATING_COMMANDS)
def test_every_simulating_command_shows_plant_config_in_its_help(command, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args([command, "--help"])
    assert "--plant-config FILE" in capsys.readouterr().out


def test_a_plant_file_replaces_only_its_fields_and_only_for_the_plant(tmp_path):
    base = load_config()
    p = _mismatch_file(tmp_path, base)
    args = build_parser().parse_args(["simulate", "--plant-config", str(p), "--case", "m_30000"])
    cfg, plant_cfg = load_configs_args(args)
    assert cfg["actuator"]["tau1"] == base["actuator"]["tau1"] and cfg["mrd"]["dm1"] == base["mrd"]["dm1"]
    assert plant_cfg["actuator"]["tau1"] == 2 * base["actuator"]["tau1"]
    assert plant_cfg["mrd"]["dm1"] == pytest.approx(1.2 * base["mrd"]["dm1"])
    # everything the file leaves out is --config's; the flags act on both
    assert plant_cfg["rope"] == base["rope"] and plant_cfg["blf"] == base["blf"]
    assert cfg["conveyance"]["ms"] == plant_cfg["conveyance"]["ms"] == 30000.0
    ids = config_ids(cfg, plant_cfg, args)
    assert ids["plant_config"] == str(p) and ids["plant_config_hash"] != ids["config_hash"] == cfg.hash
    none = config_ids(*load_configs_args(build_parser().parse_args(["simulate"])), build_parser().parse_args(["simulate"]))
    assert none["plant_config"] is None and none["plant_config_hash"] == none["config_hash"]


def test_a_scalar_per_rope_value_means_both_ropes_and_a_pair_gives_each_rope_its_own():
    base = load_config()
    same = base.with_overrides({"rope.EA": [2.96e8, 2.96e8]})
    assert same.hash == base.hash  # an old single-value configuration keeps its hash
    assert Plant.from_config(base).rope.EA == (2.96e8, 2.96e8)
    pair = base.with_overrides({"rope.EA": [2.96e8, 2.812e8], "mrd.dm1": [7512.1, 9014.52]})
    plant = Plant.from_config(pair)
    assert plant.rope.EA == (2.96e8, 2.812e8)
    assert plant.mrdp[1] == 7512.1 and plant.mrdp[N_MRD_PARAMS + 1] == 9014.52
    with pytest.raises(ConfigError, match=r"rope\.EA\[1\] \(rope 2\) = -1\.0"):
        base.with_overrides({"rope.EA": [2.96e8, -1.0]})
    with pytest.raises(ConfigError, match=r"rope\.EA = \[1\.0, 2\.0, 3\.0\]: 3 entries"):
        base.with_overrides({"rope.EA": [1.0, 2.0, 3.0]})


def test_the_plant_gives_each_damper_its_own_sehtfm_coefficients():
    base = load_config()
    plant = Plant.from_config(base.with_overrides({"mrd.dm1": [base["mrd"]["dm1"], 2 * base["mrd"]["dm1"]]}))
    # equal strokes and currents: damper 2's yield-force amplitude term is twice damper 1's
    X = plant.initial_state()
    X[plant.n_state // 2 + 2 * plant.N] = 0.05   # conveyance velocity: both strokes move at 50 mm/s
    rec = np.zeros(gk.N_REC)
    dpar = np.array([0.0, 0.0, 50.0, 50.0])
    gk.measure(1.0, X, plant.pp, plant.basis.phi1, plant.prof, plant.dp, gk.DAMPER_MRD, np.array([1.0, 1.0]), dpar,
               plant.mrdp, np.zeros(9), rec)
    one = Plant.from_config(base)
    rec1 = np.zeros(gk.N_REC)
    gk.measure(1.0, X, one.pp, one.basis.phi1, one.prof, one.dp, gk.DAMPER_MRD, np.array([1.0, 1.0]), dpar, one.mrdp,
               np.zeros(9), rec1)
    assert rec[gk.R_FM1] == rec1[gk.R_FM1] == rec1[gk.R_FM2]
    assert rec[gk.R_FM2] > rec1[gk.R_FM2] + 1000.0


def test_the_controller_refuses_per_damper_mrd_coefficients_in_its_own_configuration(tmp_path):
    text = DEFAULT_CONFIG_PATH.read_text().replace('dm1 = { value = 7512.1,', 'dm1 = { value = [7512.1, 8000.0],')
    p = tmp_path / "ctrl.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=r"mrd\.dm1 = \[7512\.1, 8000\.0\]: the controller's damper model .*--plant-config"):
        load_config(p)


def _static_eta(plant: Plant, t: float) -> float:
    """eta of the plant model's static equilibrium at time t (chi_dot = 0; the accelerations are affine in
    chi, so one linear solve finds the state where they vanish)."""
    b = plant.basis
    n = 2 * plant.N + 1
    X = np.zeros(2 * n)
    Xd = np.zeros(2 * n)

    def acc(chi):
        X[:n] = chi
        X[n:] = 0.0
        gk.rhs(t, X, Xd, plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, plant.prof, plant.dp, gk.DAMPER_NONE,
               np.zeros(2), np.zeros(4), plant.mrdp, np.zeros(9))
        return Xd[n:].copy()

    a0 = acc(np.zeros(n))
    J = np.column_stack([acc(np.eye(n)[j]) - a0 for j in range(n)])
    X[:n] = np.linalg.solve(J, -a0)
    X[n:] = 0.0
    rec = np.zeros(gk.N_REC)
    gk.measure(t, X, plant.pp, b.phi1, plant.prof, plant.dp, gk.DAMPER_NONE, np.zeros(2), np.zeros(4), plant.mrdp,
               np.zeros(9), rec)
    return rec[gk.R_ETA]


def _series_spring_eta(cfg, EA, l, vdot, d) -> float:
    """Statics of two ropes (EA_i, length l, own mass rho, top displaced by d_i) in series with their
    springs kp_i, carrying one conveyance that only translates: rope i stretches S_i l / EA_i under its end
    force and -rho vdot l^2 / (2 EA_i) under its own inertia; the springs share the conveyance's load
    S_1 + S_2 = -ms vdot; eta = (T1s - T2s + S_1 - S_2) / (ms g + S_1 + S_2)."""
    rho, ms, g = cfg["rope"]["rho"], cfg["conveyance"]["ms"], cfg["environment"]["g"]
    kp = (cfg["suspension"]["kp1"], cfg["suspension"]["kp2"])
    c = [1 / kp[i] + l / EA[i] for i in range(2)]             # series compliance [m/N]
    b = [-d[i] + rho * vdot * l * l / (2 * EA[i]) for i in range(2)]
    # S_i = (y + b_i) / c_i with sum S_i = -ms vdot
    y = (-ms * vdot - sum(b[i] / c[i] for i in range(2))) / sum(1 / ci for ci in c)
    S = [(y + b[i]) / c[i] for i in range(2)]
    eta_s = cfg["conveyance"]["e"] / cfg["conveyance"]["a"]
    return (eta_s * ms * g + S[0] - S[1]) / (ms * g + S[0] + S[1])


@pytest.mark.parametrize("where", ["accelerating at the bottom", "at rest at the top with a rope-length mismatch"])
def test_per_rope_ea_asymmetry_gives_the_eta_of_the_series_spring_statics(where):
    # stiff suspension, so the rope stiffness decides the sharing; 32 modes resolve the rope's static
    # stretch to 0.6 % (the sine basis converges as 1/N on the end compliance)
    base = load_config().with_overrides({
        "suspension.kp1": 1e8, "suspension.kp2": 1e8, "model.N": 32, "disturbance.A_w": 0.0,
        "disturbance.kappa": 0.0, "disturbance.delta_L": 0.0 if where.startswith("acc") else -2e-6})
    EA = (2.96e8, 0.95 * 2.96e8)
    etas = {}
    for name, pair in (("asymmetric", list(EA)), ("symmetric", [EA[0], EA[0]])):
        cfg = base.with_overrides({"rope.EA": pair})
        plant = Plant.from_config(cfg)
        prof = plant.profile
        t = 1e-6 if where.startswith("acc") else prof.tf + 1.0
        s, sd, sdd, l, v, vdot = profile_state(t, plant.prof)
        dist = np.zeros(9)
        disturbance_state(t, s, sd, sdd, plant.prof, plant.dp, dist)
        expected = _series_spring_eta(cfg, plant.rope.EA, l, vdot, dist[:2])
        etas[name] = (_static_eta(plant, t), expected)
    eta_s = base["conveyance"]["e"] / base["conveyance"]["a"]
    for model, expected in etas.values():
        assert model - eta_s == pytest.approx(expected - eta_s, rel=0.01)
    # the asymmetry moves eta by far more than the model's deviation from the statics, and by what they predict
    shift = etas["asymmetric"][1] - etas["symmetric"][1]
    assert abs(shift) > 20 * max(abs(m - e) for m, e in etas.values())
    assert etas["asymmetric"][0] - etas["symmetric"][0] == pytest.approx(shift, rel=0.03)


def test_a_mismatched_plant_changes_the_run_while_the_controller_keeps_the_config_model(tmp_path):
    from controller.study.mrd_strategies import make_strategy, run

    cfg = load_config()
    plant_cfg = load_plant_config(_mismatch_file(tmp_path, cfg), cfg)
    matched, mismatched = Plant.from_config(cfg), Plant.from_config(plant_cfg)
    ctrl = make_strategy("BLF-MRD-FT", cfg)
    # the controller's side: its model is the --config one, whichever plant it runs against
    model = ctrl.model(mismatched)
    assert np.array_equal(model.mrdp, matched.mrdp) and np.array_equal(model.pp, matched.pp)
    assert mismatched.mrdp[1] == pytest.approx(1.2 * model.mrdp[1])
    t_end = 3.0
    a = run(matched, ctrl, record_every=1, t_end=t_end)
    b = run(mismatched, make_strategy("BLF-MRD-FT", cfg), record_every=1, t_end=t_end)
    # a controller built from the plant's configuration acts differently on the same plant
    c = run(mismatched, make_strategy("BLF-MRD-FT", plant_cfg), record_every=1, t_end=t_end)
    assert np.max(np.abs(b["eta"] - a["eta"])) > 1e-4
    assert np.max(np.abs(b["I1_cmd"] - c["I1_cmd"])) > 1e-3
    # the plant's side: the applied current follows the plant's driver (tau x2), not the controller's
    pa = plant_cfg["actuator"]
    dt = b.dt
    lag = [driver_step(b["I1"][k - 1], b["I1_cmd"][k], dt, pa["tau1"], pa["r1max"], pa["Imax"])
           for k in range(1, len(b["I1"]))]
    assert np.max(np.abs(np.array(lag) - b["I1"][1:])) < 1e-12
    ca = cfg["actuator"]
    lag_c = [driver_step(b["I1"][k - 1], b["I1_cmd"][k], dt, ca["tau1"], ca["r1max"], ca["Imax"])
             for k in range(1, len(b["I1"]))]
    assert np.max(np.abs(np.array(lag_c) - b["I1"][1:])) > 1e-4


def test_a_plant_file_cannot_change_the_trip_direction_the_controller_is_told(tmp_path):
    p = _plant_file(tmp_path, {"profile": {"a_h": (0.5, "m/s^2"), "direction": ("down", "-")}})
    with pytest.raises(ConfigError, match=r"profile\.direction is the trip's direction.*--direction"):
        load_plant_config(p, load_config())


def test_the_demo_runs_the_service_on_the_config_and_the_can_plant_node_on_the_plant_config(tmp_path):
    from controller.bench.demo import build_demo

    cfg = load_config()
    plant_cfg = load_plant_config(_mismatch_file(tmp_path, cfg), cfg)
    demo = build_demo(cfg, realtime=False, telemetry=False, plant_cfg=plant_cfg)
    try:
        assert np.array_equal(demo.service.plant_model.mrdp, Plant.from_config(cfg).mrdp)
        assert np.array_equal(demo.node.plant.mrdp, Plant.from_config(plant_cfg).mrdp)
        assert demo.node.cfg["actuator"]["tau1"] == 2 * demo.service.cfg["actuator"]["tau1"]
    finally:
        demo.close()


def test_hoistctl_plant_names_both_configurations_in_its_json(tmp_path, capsys):
    import json

    p = _mismatch_file(tmp_path, load_config())
    assert main(["plant", "--seconds", "0.1", "--plant-config", str(p)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["plant_config"] == str(p) and out["plant_config_hash"] != out["config_hash"] == load_config().hash
