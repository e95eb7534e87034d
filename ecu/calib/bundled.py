"""The calibration shipped as package data (``ecu/calib/data``: ``ecu/``, ``maps/``,
``vehicles/``), found through :mod:`importlib.resources`, so that it works from a wheel as from
a checkout.

The loaders take file system paths (an ECU calibration names its control and planning files
relative to itself), so :func:`resource_dir` gives a real directory: the package's own folder
when it is installed as files (pip, an editable install), else a copy extracted once per
process (a zip import), removed at exit.
"""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from importlib.resources import files
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ecu.calib.control_config import ControlConfig
    from ecu.calib.ecu_config import EcuConfig
    from ecu.calib.planning_config import PlanningConfig
    from ecu.calib.road import Road
    from ecu.calib.vehicle import VehicleCalibration

DEFAULT_VEHICLE = "e_class_sedan"
"""The vehicle file the ECU and the plant use unless told otherwise."""


def _copy_tree(src: Traversable, dst: Path) -> None:
    dst.mkdir(parents=True, exist_ok=True)
    for item in src.iterdir():
        if item.is_dir():
            _copy_tree(item, dst / item.name)
        else:
            (dst / item.name).write_bytes(item.read_bytes())


@functools.cache
def resource_dir(package: str, *parts: str) -> Path:
    """A real directory holding the package data ``package/parts...`` (e.g.
    ``resource_dir("hil_tests", "scenarios")``)."""
    res = files(package).joinpath(*parts)
    if isinstance(res, Path):
        return res
    tmp = Path(tempfile.mkdtemp(prefix=f"{package}_data_"))
    atexit.register(shutil.rmtree, tmp, ignore_errors=True)
    _copy_tree(res, tmp)
    return tmp


def data_dir() -> Path:
    """The shipped calibration folder (``ecu/calib/data``)."""
    return resource_dir("ecu.calib", "data")


def default_ecu_config_file() -> Path:
    """The shipped ECU calibration (``ecu/calib/data/ecu/ecu.yaml``)."""
    return data_dir() / "ecu" / "ecu.yaml"


def default_vehicle_file() -> Path:
    """The shipped vehicle file (``ecu/calib/data/vehicles/e_class_sedan.yaml``)."""
    return bundled_vehicle(DEFAULT_VEHICLE)


def bundled_vehicle(name: str) -> Path:
    """A shipped vehicle file by name (``vehicles/NAME.yaml``)."""
    return _named(data_dir() / "vehicles", name)


def bundled_map(name: str) -> Path:
    """A shipped map file by name (``maps/NAME.yaml``, e.g. ``t4_straight``)."""
    return _named(data_dir() / "maps", name)


def bundled_names(kind: str) -> list[str]:
    """The names of the shipped files of one kind (``maps`` or ``vehicles``)."""
    return sorted(p.stem for p in (data_dir() / kind).glob("*.yaml"))


def _named(folder: Path, name: str) -> Path:
    p = folder / f"{name}.yaml"
    if not p.is_file():
        known = ", ".join(sorted(q.stem for q in folder.glob("*.yaml")))
        raise FileNotFoundError(f"no shipped {folder.name[:-1]} {name!r} (known: {known})")
    return p


def load_default_ecu_config() -> EcuConfig:
    """The shipped ECU calibration, loaded and validated."""
    from ecu.calib.ecu_config import load_ecu_config

    return load_ecu_config(default_ecu_config_file())


def load_default_control_config() -> ControlConfig:
    """The control calibration the shipped ECU calibration names."""
    from ecu.calib.control_config import load_control_config

    cfg = load_default_ecu_config()
    return load_control_config(cfg.path(cfg.control_config))


def load_default_planning_config() -> PlanningConfig:
    """The planning calibration the shipped ECU calibration names."""
    from ecu.calib.planning_config import load_planning_config

    cfg = load_default_ecu_config()
    return load_planning_config(cfg.path(cfg.planning_config))


def load_default_vehicle() -> VehicleCalibration:
    """The shipped vehicle file, loaded and validated."""
    from ecu.calib.vehicle import load_vehicle

    return load_vehicle(default_vehicle_file())


def load_bundled_map(name: str) -> Road:
    """A shipped map, loaded."""
    from ecu.calib.road import load_road

    return load_road(bundled_map(name))
