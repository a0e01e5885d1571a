"""SUMO inputs generated from the presets: network, vehicle types, routes and the binaries.

Nothing here is checked in as a SUMO file: each run writes plain ``.nod.xml``, ``.edg.xml`` and
``.con.xml`` into a temporary folder and builds the ``.net.xml`` with ``netconvert``, so the
network always is the preset's (lengths, lanes, speed limits). The geometry mirrors the
highway engine's (`momentum_highway.envs.networks.gate_network`):

* ``approach`` (``approach_lanes`` lanes) ends at the node ``split``; from there ``main``
  (straight on) and ``alt`` (bending off to the right by ``ALT_ANGLE``) both continue every
  approach lane: approach lane k connects to main lane k and alt lane k, and main and alt get at
  least as many lanes as the approach, so nobody has to change lanes at the fork;
* edge lengths are given explicitly, so the drawn geometry (alt's angle) never changes them;
* the net is built without internal junction lanes: a vehicle passes from the end of the
  approach to the start of main or alt directly, and the two roads never interact - the
  highway engine's alt is a fly-over for the same reason.

SUMO numbers its lanes from the right (lane 0 is the rightmost); highway-env from the left.

Binaries come from the ``eclipse-sumo`` wheel (``sumo.SUMO_HOME``) unless ``SUMO_HOME`` names
an install; the variable is set for child processes only, never required from the user.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from momentum_highway.scenarios import GateNetwork
from momentum_highway.vehicles import VehicleKind

__all__ = [
    "APPROACH",
    "ALT",
    "CAR_FOLLOWING",
    "MAIN",
    "HIGHWAY",
    "CarFollowing",
    "build_net",
    "gate_net_xml",
    "highway_net_xml",
    "idm_parameters",
    "sumo_binary",
    "sumo_environ",
    "sumo_home",
    "vtypes_xml",
]

APPROACH, MAIN, ALT = "approach", "main", "alt"
LANE_WIDTH = 4.0
"""m, highway-env's lane width (StraightLane.DEFAULT_WIDTH)"""
HIGHWAY = "highway"
ALT_ANGLE = 12.0
"""degrees between main and alt, as in the highway engine (drawing only: lengths are
explicit)"""


# --------------------------------------------------------------------------- binaries
def sumo_home() -> Path:
    """The SUMO installation: ``$SUMO_HOME`` if it holds ``bin/``, else the eclipse-sumo wheel's.

    Raises ImportError (naming the extra) when neither exists.
    """
    env = os.environ.get("SUMO_HOME")
    if env and (Path(env) / "bin").is_dir():
        return Path(env)
    try:
        import sumo  # the eclipse-sumo wheel
    except ImportError as exc:
        raise ImportError("SUMO is not installed: pip install 'momentum-highway[sumo]'") from exc
    return Path(sumo.SUMO_HOME)


def sumo_binary(name: str = "sumo") -> str:
    """Path of a SUMO program (``sumo``, ``sumo-gui``, ``netconvert``)."""
    for candidate in (sumo_home() / "bin" / name, sumo_home() / "bin" / f"{name}.exe"):
        if candidate.is_file():
            return str(candidate)
    found = shutil.which(name)
    if found:
        return found
    raise FileNotFoundError(f"SUMO program {name!r} not found in {sumo_home() / 'bin'} "
                            "nor on PATH: pip install 'momentum-highway[sumo]'")


def sumo_environ() -> dict[str, str]:
    """The environment for a SUMO child process: ``SUMO_HOME`` set if the user did not set it."""
    env = dict(os.environ)
    env.setdefault("SUMO_HOME", str(sumo_home()))
    return env


# --------------------------------------------------------------------------- car following
@dataclass(frozen=True)
class CarFollowing:
    """One car-following setting of the SUMO engine.

    ``model`` is SUMO's ``carFollowModel``; ``params`` the vType attributes common to every
    kind (None: SUMO's defaults for the kind's ``vClass``); ``step_length`` the SUMO step (s).
    """

    name: str
    model: str
    params: Mapping[str, float] | None
    step_length: float
    description: str


def idm_parameters() -> dict[str, float]:
    """highway-env's IDM as SUMO vType attributes (read from highway-env, not retyped).

    highway-env: a = COMFORT_ACC_MAX, b = -COMFORT_ACC_MIN (in sqrt(a b) of the desired gap),
    T = TIME_WANTED, delta = DELTA, and our bumper-to-bumper jam distance
    (`momentum_highway.highway_params.JAM_DISTANCE`) as SUMO's ``minGap``.
    """
    from momentum_highway.highway_params import IDM_CONSTANTS, JAM_DISTANCE

    return {
        "accel": IDM_CONSTANTS["COMFORT_ACC_MAX"],
        "decel": -IDM_CONSTANTS["COMFORT_ACC_MIN"],
        "tau": IDM_CONSTANTS["TIME_WANTED"],
        "delta": IDM_CONSTANTS["DELTA"],
        "minGap": float(JAM_DISTANCE),
    }


CAR_FOLLOWING: Mapping[str, CarFollowing] = {
    "idm": CarFollowing(
        "idm", "IDM", None, 0.2,
        "SUMO's IDM with highway-env's parameters, 0.2 s steps (highway-env's 5 Hz), LC2013"),
    "krauss": CarFollowing(
        "krauss", "Krauss", None, 1.0,
        "SUMO's default Krauss and LC2013 with the vClass defaults, 1 s steps (the authors')"),
}
"""The two settings: engine ``sumo`` (like-for-like IDM) and ``sumo-krauss`` (SUMO defaults)."""

_VCLASS = {"motorcycle": "motorcycle", "car": "passenger", "hgv": "truck",
           "hgv_slow": "truck", "stranded": "passenger"}
"""SUMO vehicle classes of our kinds (their defaults apply in the Krauss setting)."""


def _IDM_ACC_MAX() -> float:  # noqa: N802 (highway-env's constant's name)
    from momentum_highway.envs.vehicle import IDM_CONSTANTS

    return IDM_CONSTANTS["ACC_MAX"]


def vclass_of(kind: VehicleKind) -> str:
    return _VCLASS.get(kind.name, "passenger")


def vtypes_xml(kinds: Sequence[VehicleKind], cf: CarFollowing,
               params: Mapping[str, str] | None = None,
               vtype: Mapping[str, float] | None = None) -> str:
    """An additional file with one vType per kind: its length, width, maximum speed.

    ``params``: generic ``<param key= value=>`` children of every vType (e.g.
    ``has.ssm.device``, which equips each vehicle of the type with SUMO's SSM device).
    ``vtype``: attributes of every vType that win over ours and SUMO's defaults: LC2013's
    (``lcSpeedGain``, ``lcKeepRight``, ...; ``scenarios.LANE_CHANGE_PARAMS``) and others
    (``accel``, ``decel``, ``speedDev``, ...; ``scenarios.SUMO_VTYPE_PARAMS``).

    The mass is ours (SUMO's ``mass`` feeds only its emission models): the controllers and the
    metrics take it from the kind. ``speedFactor`` 1 without deviation, so that the road limit
    binds as in the highway engine (SUMO's default draws a factor around 1 with 10 % spread per
    vehicle). A kind that cannot drive (v_max 0, the overtake study's stranded car) gets a tiny
    maximum (SUMO needs one > 0) and is held by the engine.
    """
    cf_attrs = dict(idm_parameters()) if cf.model == "IDM" else dict(cf.params or {})
    children = "".join(f"\n        <param key={quoteattr(str(k))} value={quoteattr(str(v))}/>"
                       for k, v in (params or {}).items())
    lines = ["<additional>"]
    for kind in kinds:
        attrs = {
            "id": kind.name, "vClass": vclass_of(kind), "length": kind.length,
            "width": kind.width, "maxSpeed": max(kind.v_max, 0.01),
            "carFollowModel": cf.model, "laneChangeModel": "LC2013",
            "speedFactor": 1.0, "speedDev": 0.0,
            "color": ",".join(str(c) for c in kind.color),
            **cf_attrs,
            **dict(vtype or {}),
        }
        if cf.model == "IDM":
            # highway-env clips every IDM acceleration at +-ACC_MAX (6 m/s2); SUMO's IDM brakes
            # down to emergencyDecel (9 m/s2 by default), which matters where v* drops below
            # the current speed (a cap 10 m/s lower is reached in 1.1 s instead of 1.7 s).
            attrs["emergencyDecel"] = max(float(attrs["decel"]), _IDM_ACC_MAX())
        body = " ".join(f"{k}={quoteattr(_fmt(v))}" for k, v in attrs.items())
        lines.append(f"    <vType {body}>{children}\n    </vType>" if children
                     else f"    <vType {body}/>")
    lines.append("</additional>")
    return "\n".join(lines) + "\n"


def _fmt(value) -> str:
    return repr(float(value)) if isinstance(value, float) else str(value)


# --------------------------------------------------------------------------- networks
def _nodes(nodes: Mapping[str, tuple[float, float]]) -> str:
    rows = "\n".join(f'    <node id="{n}" x="{x:.3f}" y="{y:.3f}" type="priority"/>'
                     for n, (x, y) in nodes.items())
    return f"<nodes>\n{rows}\n</nodes>\n"


def _edges(edges: Sequence[tuple[str, str, str, int, float, float]]) -> str:
    rows = "\n".join(
        f'    <edge id="{e}" from="{a}" to="{b}" numLanes="{n}" speed="{v!r}" '
        f'length="{length!r}" width="{LANE_WIDTH!r}" spreadType="right"/>'
        for e, a, b, n, v, length in edges)
    return f"<edges>\n{rows}\n</edges>\n"


def gate_net_xml(cfg: GateNetwork) -> dict[str, str]:
    """The plain XML (``nod``, ``edg``, ``con``) of the gate network of ``cfg``."""
    lanes = int(cfg.approach_lanes)
    main_lanes = max(int(cfg.main_lanes), lanes)
    alt_lanes = max(int(cfg.alt_lanes), lanes)
    angle = math.radians(ALT_ANGLE)
    split = (cfg.approach_length, 0.0)
    nodes = {
        "approach_start": (0.0, 0.0),
        "split": split,
        "main_end": (cfg.approach_length + cfg.main_length, 0.0),
        # SUMO's y grows upwards: alt bends off to the right, downwards.
        "alt_end": (split[0] + cfg.alt_length * math.cos(angle),
                    -cfg.alt_length * math.sin(angle)),
    }
    edges = [
        (APPROACH, "approach_start", "split", lanes, cfg.approach_speed, cfg.approach_length),
        (MAIN, "split", "main_end", main_lanes, cfg.main_speed, cfg.main_length),
        (ALT, "split", "alt_end", alt_lanes, cfg.alt_speed, cfg.alt_length),
    ]
    # The highway engine's approach lane k (from the left) continues into main and alt lane k
    # (from the left): in SUMO's numbering from the right, the approach lines up with the left
    # lanes of main and alt, and main's extra lanes are on its right. ``pass``: no right of
    # way to give at the fork (without it SUMO makes alt-bound vehicles of the left lane
    # yield to main-bound ones of the right lane, whose paths it sees crossing).
    cons = "\n".join(
        f'    <connection from="{APPROACH}" to="{to}" fromLane="{k}" toLane="{k + n - lanes}" '
        f'pass="true"/>'
        for to, n in ((MAIN, main_lanes), (ALT, alt_lanes)) for k in range(lanes))
    return {"nod": _nodes(nodes), "edg": _edges(edges),
            "con": f"<connections>\n{cons}\n</connections>\n"}


def highway_net_xml(length: float, lanes: int, speed_limit: float) -> dict[str, str]:
    """A straight highway, edge ``highway`` (the overtake study's road)."""
    nodes = {"a": (0.0, 0.0), "b": (float(length), 0.0)}
    return {"nod": _nodes(nodes),
            "edg": _edges([(HIGHWAY, "a", "b", int(lanes), float(speed_limit), float(length))])}


def build_net(xml: Mapping[str, str], folder: str | os.PathLike[str], name: str = "net") -> Path:
    """Write the plain XML files into ``folder`` and run ``netconvert``; returns the net file."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for ext, text in xml.items():
        paths[ext] = folder / f"{name}.{ext}.xml"
        paths[ext].write_text(text)
    net = folder / f"{name}.net.xml"
    cmd = [sumo_binary("netconvert"), "--node-files", str(paths["nod"]),
           "--edge-files", str(paths["edg"]), "--output-file", str(net),
           # No internal junction lanes: main and alt never interact at the split (see above).
           "--no-internal-links", "true", "--no-turnarounds", "true",
           "--offset.disable-normalization", "true", "--no-warnings", "true"]
    if "con" in paths:
        cmd += ["--connection-files", str(paths["con"])]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=sumo_environ(), check=False)
    if proc.returncode != 0 or not net.is_file():
        raise RuntimeError(f"netconvert failed (exit {proc.returncode}): "
                           f"{(proc.stderr or proc.stdout).strip()[:2000]}")
    return net
