"""``--engine highway``: the registered highway-env envs behind the engine contract.

The env is built from preset terms only (study, scenario, overrides, duration) and stepped with
no agent; the episode is read through the env's public results (``history_arrays``,
``vehicle_table``, ``trace_arrays``, ``safety_arrays``, ``trajectory_table``), never its
internals. The surrogate safety measures are streamed by the env after every simulation frame
(always: 0.4 ms per frame, 15-20 % of a combined run's CPU time, measured); trajectories are recorded only when a path is given.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from momentum_highway.engines.base import Engine, GateEpisode, OvertakeEpisode, vehicle_columns
from momentum_highway.scenarios import GateSetup, OvertakeScenario

__all__ = ["STUDY_ENV_IDS", "HighwayEngine", "overtake_env_config"]

STUDY_ENV_IDS: Mapping[str, str] = {
    "access": "momentum-access-v0",
    "combined": "momentum-combined-v0",
    "overtake": "momentum-overtake-v0",
}
"""gymnasium ids of the highway engine, per study."""


def overtake_env_config(scenario: OvertakeScenario) -> dict[str, Any]:
    """The ``momentum-overtake-v0`` config of an overtake preset (SI units).

    Parameters
    ----------
    scenario : OvertakeScenario
        The scene ([`OvertakeScenario`][momentum_highway.scenarios.OvertakeScenario]).

    Returns
    -------
    dict
        The env's config keys: ``leader``, ``follower``, ``speed_control``, the speed
        controller's ``dv_self_max``, ``dv_other_max`` (m/s), ``radius`` (m) and
        ``control_period`` (s), ``v_max``, ``v_min`` (m/s), ``lanes``, ``road_length`` (m),
        ``duration`` (s) and ``speed_actuation``.

    Examples
    --------
    >>> from momentum_highway.scenarios import OVERTAKE_PRESET
    >>> overtake_env_config(OVERTAKE_PRESET)["leader"]
    'hgv'
    """
    return {
        "leader": scenario.leader, "follower": scenario.follower,
        "speed_control": scenario.speed_control,
        "dv_self_max": scenario.speed.dv_self_max, "dv_other_max": scenario.speed.dv_other_max,
        "radius": scenario.speed.radius, "control_period": scenario.speed.period,
        "v_max": scenario.v_max, "v_min": scenario.v_min, "lanes": scenario.lanes,
        "road_length": scenario.road_length, "duration": scenario.duration,
        "speed_actuation": scenario.speed_actuation,
    }


def _run_to_end(env) -> dict:
    info: dict = {}
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(0)
        done = bool(terminated or truncated)
    return info


def _save_trajectories(base, path: str | Path | None) -> None:
    if path is not None:
        from momentum_highway.resultio import write_npz_atomic
        from momentum_highway.trajectories import TRAJECTORY_KEYS

        table = base.trajectory_table()
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        write_npz_atomic({k: table[k] for k in TRAJECTORY_KEYS}, Path(path))


class HighwayEngine(Engine):
    """The highway-env engine ``highway``: the registered gymnasium envs, one run at a time.

    Every study and the overtake scenes run here, with trajectories; the reference engine of the
    paper's reproduction.
    """
    name = "highway"
    traffic = True
    batch_size = 1
    records_trajectories = True
    supports_overtake = True
    overtake_trajectories = True
    one_run_per_process = False

    def run_gate(self, setup: GateSetup, seed: int, *,
                 trajectories: str | Path | None = None) -> GateEpisode:
        """One run: the study's env built from preset terms, stepped to its end with no agent.

        Parameters
        ----------
        setup : GateSetup
            The run in preset terms (its study, scenario, overrides and duration build the
            env).
        seed : int
            The run seed (the env's reset seed).
        trajectories : str or pathlib.Path, optional
            A ``.npz`` path for the run's trajectory table.

        Returns
        -------
        GateEpisode
            With the run's surrogate safety measures.
        """
        import gymnasium as gym

        import momentum_highway  # noqa: F401  (registers the env ids in a fresh worker)

        config = {"scenario": setup.scenario, "duration": setup.duration,
                  **dict(setup.overrides), "trajectories": trajectories is not None}
        env = gym.make(STUDY_ENV_IDS[setup.study], config=config)
        try:
            env.reset(seed=int(seed))
            _run_to_end(env)
            base = env.unwrapped
            _save_trajectories(base, trajectories)
            return GateEpisode(
                history=base.history_arrays(),
                vehicles=vehicle_columns(base.vehicle_table()),
                crashes=int(base.crashes),
                crashes_on_main=int(base.crashes_controlled),
                period=float(base.config["control_period"]),
                engine=self.name,
                safety=base.safety_arrays(),
            )
        finally:
            env.close()

    def run_overtake(self, scenario: OvertakeScenario, seed: int, *,
                     video: str | Path | None = None,
                     trajectories: str | Path | None = None) -> OvertakeEpisode:
        """One overtake scene in ``momentum-overtake-v0``.

        Parameters
        ----------
        scenario : OvertakeScenario
            The scene ([`overtake_env_config`][momentum_highway.engines.highway.overtake_env_config]
            makes its config).
        seed : int
            The env's reset seed.
        video : str or pathlib.Path, optional
            A file to render every simulation frame into
            ([`RecordFrames`][momentum_highway.video.RecordFrames]).
        trajectories : str or pathlib.Path, optional
            A ``.npz`` path for the scene's trajectory table.

        Returns
        -------
        OvertakeEpisode
            With the surrogate safety measures per role in ``extra``.
        """
        import gymnasium as gym

        import momentum_highway  # noqa: F401
        from momentum_highway.video import RecordFrames

        config = {**overtake_env_config(scenario), "trajectories": trajectories is not None}
        env = gym.make(STUDY_ENV_IDS["overtake"], config=config,
                       render_mode="rgb_array" if video else None)
        if video:
            env = RecordFrames(env, video)
        try:
            env.reset(seed=int(seed))
            info = _run_to_end(env)
            base = env.unwrapped
            record = base.tracker.records[base.follower.vid]
            params = {k: float(base.config[k])
                      for k in ("radius", "dv_self_max", "dv_other_max", "v_max", "v_min")}
            trace = base.trace_arrays()
            extra = base.safety_summary()
            _save_trajectories(base, trajectories)
        finally:
            video_path = env.close()
        return OvertakeEpisode(
            trace=trace, params=params, risk_self=float(record.risk_self),
            risk_other=float(record.risk_other), overtaken=bool(info.get("overtaken", False)),
            crashed=bool(info.get("crashed", False)), engine=self.name,
            video=Path(video_path) if video and video_path else None, extra=extra)
