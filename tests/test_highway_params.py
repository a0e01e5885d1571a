"""highway-env's constants written as numbers (``momentum_highway.highway_params``) are the
installed highway-env's, read in a fresh process before any scene can change them."""

from __future__ import annotations

import ast
import json
import subprocess
import sys

from momentum_highway import highway_params

_READ = """
import json
from highway_env.road.lane import AbstractLane
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
names = %r
print(json.dumps({"idm": {n: float(getattr(IDMVehicle, n)) for n in names},
                  "lane_width": float(AbstractLane.DEFAULT_WIDTH),
                  "kp_lateral": float(ControlledVehicle.KP_LATERAL)}))
"""


def test_constants_are_highway_envs():
    names = sorted(highway_params.IDM_CONSTANTS)
    out = subprocess.run([sys.executable, "-c", _READ % names], capture_output=True, text=True,
                         check=True).stdout
    theirs = json.loads(out.strip().splitlines()[-1])
    assert theirs["idm"] == highway_params.IDM_CONSTANTS
    assert theirs["lane_width"] == highway_params.LANE_WIDTH
    assert theirs["kp_lateral"] == highway_params.KP_LATERAL


def test_highway_vehicles_pin_the_same_constants():
    from momentum_highway.envs.vehicle import MomentumVehicle

    for name, value in highway_params.IDM_CONSTANTS.items():
        assert getattr(MomentumVehicle, name) == value, name


def _heavy_modules_after(statement: str) -> list[str]:
    """The modules of highway-env, pygame and matplotlib a fresh interpreter holds after
    ``statement``."""
    code = (f"import sys; {statement}; print(sorted(m for m in sys.modules if "
            "m.split('.')[0] in ('highway_env', 'pygame', 'matplotlib')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    return ast.literal_eval(out.strip().splitlines()[-1])


def test_the_batch_engine_does_not_import_highway_env():
    # What a Monte Carlo worker imports to run the batch engine: no highway-env (its import
    # brings every environment, pygame and matplotlib's pyplot).
    heavy = _heavy_modules_after("from momentum_highway.engines.batch import BatchEngine")
    assert not [m for m in heavy if m.split(".")[0] in ("highway_env", "pygame")], heavy


def test_the_command_line_parser_does_not_import_highway_env():
    # Every command builds the whole parser first (evaluate and train's choices included):
    # highway-env, pygame and pyplot there cost each command about 1 s and 80 MB.
    assert _heavy_modules_after(
        "from momentum_highway.cli import build_parser; build_parser()") == []
