"""``python -m benchmarks``: engine speed, scaling, and the paper's studies at full size.

Every number is measured in this run, on this machine, and printed beside a baseline measured
in the same run (never a stored figure):

1. **Engines.** Simulated vehicle-seconds per wall second of stock highway-env (a
   ``highway-fast-v0`` scene with as many vehicles as the combined study's road holds), our
   highway engine (one combined run), the batch engine (a batch of combined runs stepped together)
   and, when the ``sumo`` extra is installed, the SUMO engine; as microseconds per
   vehicle-step (one vehicle advanced one 0.2 s frame) and as ratios to our highway engine.
2. **Scaling** of the batch engine with the number of runs in a batch and with demand.
3. **The batch engine's frame** (:mod:`benchmarks.bench_frame`): ns per vehicle-step of the
   compiled frame at 1, 10, 100 and 250 runs with the gate, lane changes, speed control and
   the safety measures on (combined D), against the numpy frame it replaced (a frozen copy in
   the benchmark) and a bare compiled IDM floor; a profile; the first call cold and cached.
4. **The wrappers' cost** (:mod:`benchmarks.bench_wrappers`): the median step of stock
   ``highway-fast-v0`` and ``highway-v0`` against the same tasks wrapped in
   ``MassAssignment`` + ``MomentumSpeedControl`` (safety measures every frame), interleaved.
5. ``--full``: the combined (6 x 100 x 3600 s) and access (3 x 1000 x 1000 s) studies at the
   paper's size on the batch engine, through the command line as a user runs them: wall time
   and peak memory (resident set of the whole process tree, sampled).

Writes ``OUT/benchmarks.json`` and ``OUT/scaling.png`` (default OUT: ``out/benchmarks``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

FRAME_HZ = 5  # the gate envs' simulation frequency: one vehicle-step is 0.2 s


def machine() -> dict:
    import numpy

    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    model = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = None
    try:
        import psutil

        mem = round(psutil.virtual_memory().total / 2**30, 1)
    except ImportError:
        pass
    return {"cpu": model, "cores": cores, "memory_gib": mem, "python": platform.python_version(),
            "numpy": numpy.__version__, "platform": platform.platform()}


def vehicle_seconds(episodes) -> float:
    """Vehicle-seconds in the network, from each run's per-tick counts."""
    total = 0.0
    for ep in episodes:
        h = ep.history
        total += float(np.sum(h["on_main"]) + np.sum(h["on_approach"]) + np.sum(h["on_alt"]))
    return total * episodes[0].period


def gate_engine_rate(engine: str, scenario: str, duration: float, runs: int, seed: int = 0,
                     study: str = "combined", **overrides) -> dict:
    from momentum_highway.engines import get_engine
    from momentum_highway.scenarios import resolve_gate_setup

    setup = resolve_gate_setup(study, scenario, overrides, duration, 0.0)
    eng = get_engine(engine)
    if engine == "batch":
        # Its compiled code loads from the disk cache on first use in a process (about
        # 0.4 s, reported apart as the cached first call): not a cost per vehicle-step.
        eng.run_gate(resolve_gate_setup(study, scenario, overrides, 10.0, 0.0), seed)
    t0 = time.perf_counter()
    episodes = (eng.run_gate_batch([setup] * runs, list(range(seed, seed + runs)))
                if runs > 1 else [eng.run_gate(setup, seed)])
    wall = time.perf_counter() - t0
    vs = vehicle_seconds(episodes)
    return {"engine": engine, "scenario": f"{study} {scenario}", "runs": runs,
            "duration_s": duration, "wall_s": wall, "vehicle_seconds": vs,
            "vehicles_mean": vs / (runs * duration),
            "veh_s_per_wall_s": vs / wall, "us_per_vehicle_step": wall / (vs * FRAME_HZ) * 1e6}


def stock_highway_rate(vehicles: int, duration: float, seed: int = 0) -> dict:
    """highway-fast-v0 (IDM/MOBIL traffic, 5 Hz) with ``vehicles`` vehicles, no rendering."""
    import gymnasium as gym
    import highway_env  # noqa: F401

    env = gym.make("highway-fast-v0", config={"vehicles_count": vehicles - 1,
                                              "duration": duration, "simulation_frequency": 5,
                                              "policy_frequency": 1})
    env.reset(seed=seed)
    base = env.unwrapped
    steps, vs = 0, 0.0
    t0 = time.perf_counter()
    while steps < duration:
        _, _, term, trunc, _ = env.step(1)  # IDLE
        vs += len(base.road.vehicles)
        steps += 1
        if term or trunc:
            env.reset(seed=seed + steps)
    wall = time.perf_counter() - t0
    env.close()
    return {"engine": "stock highway-env", "scenario": f"highway-fast-v0, {vehicles} vehicles",
            "runs": 1, "duration_s": duration, "wall_s": wall, "vehicle_seconds": vs,
            "vehicles_mean": vs / duration, "veh_s_per_wall_s": vs / wall,
            "us_per_vehicle_step": wall / (vs * FRAME_HZ) * 1e6}


def engines(duration: float, batch_runs: int) -> list[dict]:
    from momentum_highway.engines import EngineUnavailable

    ours = gate_engine_rate("highway", "A", duration, 1)
    rows = [stock_highway_rate(int(round(ours["vehicles_mean"])), duration), ours,
            gate_engine_rate("batch", "A", duration, batch_runs)]
    for name in ("sumo", "sumo-krauss"):
        try:
            rows.append(gate_engine_rate(name, "A", duration, 1))
        except (EngineUnavailable, ValueError) as exc:
            print(f"  ({name} skipped: {exc})")
    base = ours["veh_s_per_wall_s"]
    for r in rows:
        r["ratio_to_highway_engine"] = r["veh_s_per_wall_s"] / base
    return rows


def scaling(duration: float) -> dict:
    by_runs = [gate_engine_rate("batch", "A", duration, n) for n in (1, 10, 50, 100, 250)]
    by_demand = [dict(gate_engine_rate("batch", "A", duration, 100, arrival_probability=p),
                      arrival_probability=p) for p in (0.1, 0.2, 0.4, 0.6)]
    return {"runs": by_runs, "demand": by_demand}


class _PeakRSS:
    """Samples the resident set of a process and its descendants (the runner's workers)."""

    def __init__(self, pid: int, every: float = 0.25) -> None:
        import psutil

        self.proc, self.every, self.peak = psutil.Process(pid), every, 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import psutil

        while not self._stop.is_set():
            try:
                procs = [self.proc, *self.proc.children(recursive=True)]
                total = 0
                for p in procs:
                    try:
                        total += p.memory_info().rss
                    except psutil.Error:
                        pass
                self.peak = max(self.peak, total)
            except psutil.Error:
                pass
            time.sleep(self.every)

    def stop(self) -> int:
        self._stop.set()
        self._thread.join()
        return self.peak


def full_study(study: str, jobs: int | None) -> dict:
    """One study at the paper's size on the batch engine, as the CLI runs it."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "momentum_highway.cli", study, "--engine", "batch",
               "--runs", "100" if study == "combined" else "1000", "--no-frame",
               "--out", str(Path(tmp) / study)]
        if jobs:
            cmd += ["--jobs", str(jobs)]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
        sampler = _PeakRSS(proc.pid)
        code = proc.wait()
        peak = sampler.stop()
        wall = time.perf_counter() - t0
        if code != 0:
            raise RuntimeError(f"{' '.join(cmd)} exited with {code}")
        summary = json.loads((Path(tmp) / study / "summary.json").read_text())
    runs = 6 * 100 if study == "combined" else 3 * 1000
    return {"study": study, "engine": "batch", "runs": runs, "wall_s": wall,
            "peak_rss_gib": peak / 2**30, "n_ok": summary.get("n_ok")}


def plot_scaling(result: dict, path: Path) -> Path:
    from momentum_highway.plots import new_figure, save_figure

    fig = new_figure(figsize=(9.0, 3.4))
    ax1, ax2 = fig.subplots(1, 2)
    runs = result["scaling"]["runs"]
    ax1.plot([r["runs"] for r in runs], [r["us_per_vehicle_step"] for r in runs], "o-")
    ax1.set_xscale("log")
    ax1.set_xlabel("runs stepped together")
    ax1.set_ylabel("µs per vehicle-step")
    demand = result["scaling"]["demand"]
    ax2.plot([r["vehicles_mean"] for r in demand], [r["us_per_vehicle_step"] for r in demand],
             "o-")
    for r in demand:
        ax2.annotate(f"p={r['arrival_probability']:g}", (r["vehicles_mean"],
                                                         r["us_per_vehicle_step"]), fontsize=8)
    ax2.set_xlabel("vehicles per run in the network (demand)")
    ax2.set_ylabel("µs per vehicle-step (100 runs)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0)
    highway = next(r for r in result["engines"] if r["engine"] == "highway")
    fig.suptitle(f"batch engine, combined A; our highway engine: "
                 f"{highway['us_per_vehicle_step']:.0f} µs per vehicle-step", fontsize=10)
    return save_figure(fig, path)


def _print_rows(rows: list[dict]) -> None:
    for r in rows:
        ratio = r.get("ratio_to_highway_engine")
        print(f"  {r['engine']:18s} {r['scenario']:30s} runs {r['runs']:4d}  "
              f"{r['veh_s_per_wall_s']:10.0f} veh-s/s  {r['us_per_vehicle_step']:8.2f} us/veh-step"
              + (f"  x{ratio:7.1f} vs our highway engine" if ratio is not None else ""))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=300.0,
                        help="simulated seconds per benchmark run (default 300)")
    parser.add_argument("--full", action="store_true",
                        help="also run both studies at the paper's size (about 10 minutes)")
    parser.add_argument("--jobs", type=int, default=None, help="workers for --full")
    parser.add_argument("--frame-duration", type=float, default=200.0,
                        help="simulated seconds per run of the frame benchmark (default 200)")
    parser.add_argument("--out", default="out/benchmarks")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result: dict = {"machine": machine(), "duration_s": args.duration}
    print("machine:", json.dumps(result["machine"]))
    print("engines (combined A, same seeds):")
    from momentum_highway.engines import get_engine

    # The batch engine at its own batch size (what a study of that many runs gets).
    result["engines"] = engines(args.duration, get_engine("batch").batch_size)
    _print_rows(result["engines"])
    batch = next(r for r in result["engines"] if r["engine"] == "batch")
    stock = result["engines"][0]
    print(f"  batch / stock highway-env: x{batch['veh_s_per_wall_s'] / stock['veh_s_per_wall_s']:.0f}"
          f"; batch vs SUMO FAQ's ~4 us/veh-step: x{4.0 / batch['us_per_vehicle_step']:.1f}")
    print("batch engine scaling:")
    result["scaling"] = scaling(args.duration)
    _print_rows(result["scaling"]["runs"])
    _print_rows(result["scaling"]["demand"])
    print("batch engine's frame (combined D: gate, lane changes, speed control, safety "
          "measures), ns per vehicle-step:")
    from benchmarks.bench_frame import frame_benchmark

    result["frame"] = frame_benchmark(args.frame_duration)
    print("the wrappers' cost per step (MassAssignment + MomentumSpeedControl):")
    from benchmarks.bench_wrappers import TASKS, wrapper_overhead

    result["wrappers"] = [wrapper_overhead(task) for task in TASKS]
    for r in result["wrappers"]:
        print(f"  {r['task']:16s} stock {r['stock_ms']:7.1f} ms  wrapped {r['wrapped_ms']:7.1f} ms"
              f"  +{100 * r['overhead']:.1f} %")
    if args.full:
        print("full-size studies on the batch engine:")
        result["full"] = [full_study(s, args.jobs) for s in ("combined", "access")]
        for r in result["full"]:
            print(f"  {r['study']:9s} {r['runs']:5d} runs  wall {r['wall_s']:7.1f} s  "
                  f"peak memory {r['peak_rss_gib']:.2f} GiB")
    fig = plot_scaling(result, out / "scaling.png")
    (out / "benchmarks.json").write_text(json.dumps(result, indent=2))
    print(f"wrote {out / 'benchmarks.json'} and {fig}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
