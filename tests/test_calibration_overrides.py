"""Calibration values by dotted path (``ecu --set PATH=VALUE``, ecu/calib/overrides.py) and a
scenario's ``ecu.calibration`` mapping that the HIL runner passes as ``--set`` options."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from ecu.calib.control_config import load_control_config
from ecu.calib.ecu_config import DEFAULT_ECU_CONFIG, load_ecu_config
from ecu.calib.loader import ConfigError
from ecu.calib.overrides import check_sets, materialise, parse_set, parse_sets, split_path
from ecu.calib.planning_config import load_planning_config

REPO = Path(__file__).resolve().parents[1]
MAP = REPO / "ecu" / "calib" / "data" / "maps" / "t4_straight.yaml"
ECU = Path(sys.executable).parent / "ecu"


def test_parse_set_values_are_yaml():
    assert parse_set("control.acc.accel_min_mps2=-3.5") == ("control.acc.accel_min_mps2", -3.5)
    assert parse_set("ecu.loop.gc_in_slack=false") == ("ecu.loop.gc_in_slack", False)
    assert parse_set("control.controller=linear_mpc_2dof")[1] == "linear_mpc_2dof"
    assert parse_set("ecu.loop.cpus=[0, 1]")[1] == [0, 1]
    assert parse_sets(["ecu.a.b=1", "ecu.a.b=2"]) == {"ecu.a.b": 2}  # the later one wins


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("control.acc.accel_min_mps2", "expected PATH=VALUE"),
        ("=1", "expected PATH=VALUE"),
        ("acc.accel_min_mps2=1", "a path starts with the file it sets, ecu., control., planning."),
        ("control=1", "a path starts with the file it sets"),
        ("control.acc..x=1", "the keys are names separated by dots"),
        ("control.acc.accel_min_mps2=", "give a value"),
        ("control.acc.accel_min_mps2=[1", "is not YAML"),
    ],
)
def test_malformed_set_is_one_line(text, message):
    with pytest.raises(ValueError) as exc:
        parse_set(text)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_split_path():
    assert split_path("planning.speed.x") == ("planning", ["speed", "x"])


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        ({"control.acc.accel_min_mps2": 5.0},
         "control.yaml: acc.accel_min_mps2: must be"),
        ({"control.acc.accel_min_mps": -3.0},
         "control.yaml: acc: unknown key(s) accel_min_mps (allowed: "),
        ({"ecu.safe_stop.decel_mps2": 99},
         "ecu.yaml: safe_stop.decel_mps2: must be <= 6, got 99 "
         "(--set ecu.safe_stop.decel_mps2=99)"),
        ({"planning.nothing.x": 1}, "planning.yaml: planning: unknown key(s) nothing"),
        ({"control.acc": 3}, "control.yaml: acc: expected a mapping for AccConfig, got int"),
        ({"ecu.loop.cycle_time_s": "fast"}, "ecu.yaml: loop.cycle_time_s: expected a number"),
    ],
)  # fmt: skip
def test_unknown_path_or_bad_value_is_the_loaders_error(sets, message):
    with pytest.raises(ConfigError) as exc:
        check_sets(DEFAULT_ECU_CONFIG, sets)
    text = str(exc.value)
    assert message in text, text
    assert "\n" not in text and "--set " in text


def test_overrides_reach_the_loaded_calibration_and_nothing_else_changes(tmp_path):
    sets = {
        "control.acc.accel_min_mps2": -3.5,
        "planning.lane_change.min_duration_s": 5.0,
        "ecu.safe_stop.decel_mps2": 3.0,
    }
    path = materialise(DEFAULT_ECU_CONFIG, sets, tmp_path / "calib")
    cfg = load_ecu_config(path)
    assert cfg.safe_stop.decel_mps2 == 3.0
    ctrl = load_control_config(cfg.path(cfg.control_config))
    plan = load_planning_config(cfg.path(cfg.planning_config))
    assert ctrl.acc.accel_min_mps2 == -3.5
    assert plan.lane_change.min_duration_s == 5.0
    # every other value as in the ECU's own files
    ref = load_ecu_config(DEFAULT_ECU_CONFIG)
    ref_ctrl = load_control_config(ref.path(ref.control_config))
    assert ctrl.acc.accel_max_mps2 == ref_ctrl.acc.accel_max_mps2
    assert ctrl.monitor == ref_ctrl.monitor and cfg.loop == ref.loop
    assert cfg.source_dir == str((tmp_path / "calib").resolve())
    # the ECU's own files are untouched
    raw = yaml.safe_load(Path(ref.path(ref.control_config)).read_text())
    assert raw["acc"]["accel_min_mps2"] != -3.5


def test_ecu_cli_set_runs_and_bad_set_exits_2_with_one_line(capsys):
    from ecu.cli import main

    assert main(["--map", str(MAP), "--bus", "virtual", "--set", "control.acc=3"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ecu: ") and "acc: expected a mapping" in err and "\n" not in err
    assert main(["--map", str(MAP), "--bus", "virtual", "--set", "nope.x=1"]) == 2
    assert "a path starts with the file it sets" in capsys.readouterr().err
    proc = subprocess.run(
        [str(ECU), "--map", str(MAP), "--bus", "virtual", "--duration", "0.05",
         "--set", "control.acc.accel_min_mps2=-3.5", "--set", "ecu.safe_stop.decel_mps2=3"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert '"event": "start"' in proc.stdout


def test_scenario_calibration_becomes_set_options_and_is_validated(tmp_path):
    from hil_tests.checks import parse_sections
    from hil_tests.runner import validate_scenario

    ecu, _ = parse_sections(
        {"desired_speed_mps": 20.0,
         "calibration": {"control.acc.accel_min_mps2": -3.5, "ecu.loop.cpus": [0, 1]}},
        {},
    )  # fmt: skip
    args = ecu.cli_args(tmp_path)
    assert args == ["--max-speed", "20.0", "--set", "control.acc.accel_min_mps2=-3.5",
                    "--set", "ecu.loop.cpus=[0, 1]"]  # fmt: skip
    # each --set text parses back to the scenario's value
    assert parse_sets([args[3], args[5]]) == ecu.calibration
    with pytest.raises(ConfigError, match=r"ecu.calibration.acc.x: --set acc.x"):
        parse_sections({"calibration": {"acc.x": 1}}, {})
    base = yaml.safe_load((REPO / "hil_tests/scenarios/acc_lead_brakes_to_stop.yaml").read_text())
    base["map"] = str(MAP)
    base["vehicle"] = str(REPO / "ecu/calib/data/vehicles/e_class_sedan.yaml")
    base["ecu"]["calibration"] = {"control.acc.accel_min_mps2": 7.0}
    sc = tmp_path / "s.yaml"
    sc.write_text(yaml.safe_dump(base))
    with pytest.raises(ConfigError) as exc:
        validate_scenario(sc)
    text = str(exc.value)
    assert text.startswith(f"{sc}: ecu.calibration: ") and "acc.accel_min_mps2" in text, text
    base["ecu"]["calibration"] = {"control.acc.accel_min_mps2": -3.5}
    sc.write_text(yaml.safe_dump(base))
    validate_scenario(sc)


def test_the_judge_reads_the_limits_the_scenarios_ecu_runs_with(tmp_path):
    """The monitor limits the judge checks the steering against, and the input timeout that
    decides a disturbed bench, are those of the scenario's calibration with its overrides
    (not the shipped files'): a changed value moves them, an unchanged scenario keeps them."""
    import math

    from hil_tests.runner import input_timeout_min_s, scenario_calibration, scenario_monitor_limits
    from plant_sim.scenario import load_scenario

    base = yaml.safe_load((REPO / "hil_tests/scenarios/acc_lead_brakes_to_stop.yaml").read_text())
    base["map"] = str(MAP)
    base["vehicle"] = str(REPO / "ecu/calib/data/vehicles/e_class_sedan.yaml")
    sc = tmp_path / "s.yaml"

    def judged(calibration):
        base["ecu"]["calibration"] = calibration
        sc.write_text(yaml.safe_dump(base))
        s = load_scenario(sc)
        cfg, _ = scenario_calibration(s, sc)
        return scenario_monitor_limits(s, sc), input_timeout_min_s(cfg)

    shipped_limits, shipped_timeout = judged({})
    cycle = load_ecu_config(DEFAULT_ECU_CONFIG).loop.cycle_time_s
    rate = load_control_config(
        load_ecu_config(DEFAULT_ECU_CONFIG).path("control.yaml")
    ).monitor.steer_wheel_rate_max_degps
    assert shipped_limits.steer_step_max_rad == pytest.approx(math.radians(rate) * cycle)
    limits, timeout = judged(
        {"control.monitor.steer_wheel_rate_max_degps": rate * 1.2,
         "ecu.supervision.timeout_factor": 9.0}
    )  # fmt: skip
    assert limits.steer_step_max_rad == pytest.approx(shipped_limits.steer_step_max_rad * 1.2)
    assert limits.steer_wheel_angle_max_rad == shipped_limits.steer_wheel_angle_max_rad
    assert timeout > shipped_timeout
    assert judged({"control.acc.accel_min_mps2": -3.5}) == (shipped_limits, shipped_timeout)


def test_a_sweep_maps_a_parameter_onto_one_calibration_value(tmp_path):
    from hil_tests.sweep import expand, load_sweep

    doc = {
        "name": "calib", "base": "acc_lead_brakes_to_stop",
        "parameters": {"grid": [{"name": "amin",
                                 "path": "ecu.calibration.control.acc.accel_min_mps2",
                                 "values": [-2.9, -5.0]}]},
    }  # fmt: skip
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(doc))
    cases = expand(load_sweep(p))
    got = [yaml.safe_load(c.scenario_yaml)["ecu"]["calibration"] for c in cases]
    assert got == [{"control.acc.accel_min_mps2": -2.9}, {"control.acc.accel_min_mps2": -5.0}]
    doc["parameters"]["grid"][0]["values"] = [-2.9, 4.0]
    p.write_text(yaml.safe_dump(doc))
    from hil_tests.sweep import SweepError

    with pytest.raises(SweepError, match=r"case amin=4-.*ecu.calibration: .*acc.accel_min_mps2"):
        expand(load_sweep(p))
