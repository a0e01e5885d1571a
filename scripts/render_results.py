"""Write the results pages' figures and tables from a ``momentum-highway reproduce`` folder.

    python scripts/render_results.py OUT_DIR       # OUT_DIR: what `reproduce --out` wrote
    python scripts/render_results.py OUT_DIR --validation DIR/validation.json

Writes, from the run's outputs (nothing here is typed by hand):

* ``docs/results/figures/``: the access and combined studies' own figures (copied, kept under
  150 kB), and from ``engines/validation.json`` (or ``--validation``, what
  ``validate-engines`` writes) risk per scenario and engine with 95 % intervals and the claims
  matrix as a coloured grid;
* the generated blocks (between ``<!-- render_results: begin NAME -->`` and ``end``) of
  ``docs/results/reproduction.md`` (the claims table, our figures beside the paper's),
  ``engines.md`` and ``sumo.md`` (the figures).

The drawing is in ``momentum_highway.plots.results``; the claims' tests in
``momentum_highway.report.claims``.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
COMMAND = "python scripts/render_results.py OUT_DIR"
MAX_BYTES = 150_000

#: The paper's figures of the access and combined studies, in the LaTeX source's order (the
#: figure counter: Figs. 1-2 injury curves, 3 the restricted area, 4 the block diagram):
#: (numbers, study folder, our file, title, what the paper's figure shows).
PAPER_FIGURES: tuple[tuple[tuple[int, ...], str, str, str, str], ...] = (
    ((5,), "access", "probability_functions.png", "the probability functions",
     "the probability functions that shape each class's access probability as functions of "
     "the control output π"),
    ((6,), "access", "arrival_rates.png", "arrival rates",
     "the mean arrival rates per scenario and class over time (veh/min; 1, 6 and 11 vehicles "
     "per class per minute in A, B and C)"),
    ((7,), "access", "control_error.png", "control error",
     "the mean control error e(k), shaded ± σ/2: close to zero in B and C, a constant "
     "positive error in A, where fewer vehicles ask than the road could take"),
    ((8,), "access", "access_share_A.png", "access shares in A",
     "the mean access share of classes I–III in scenario A over time"),
    ((9,), "access", "access_share_B.png", "access shares in B",
     "the mean access share of classes I–III in scenario B over time"),
    ((10,), "access", "access_share_C.png", "access shares in C",
     "the mean access share of classes I–III in scenario C over time"),
    ((12, 15), "combined", "class_mix.png", "class mix",
     "the composition of the admitted flow: Fig. 12 for A–D (with access control, C and D, "
     "half the vehicles are admitted and light ones more often), Fig. 15 for C–F (the same "
     "number of vehicles, so access control only changes the class mix)"),
    ((13, 16), "combined", "risk_exceedance.png", "risk exceedance",
     "the average risk threshold exceedance, to self and to others: Fig. 13 for A–D, "
     "Fig. 16 for C–F"),
    ((14, 17), "combined", "travel_times.png", "travel times",
     "the average travel times on the restricted road: Fig. 14 for A–D, Fig. 17 for C–F"),
)


def _load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _figs(numbers: tuple[int, ...]) -> str:
    return ("Fig. " if len(numbers) == 1 else "Figs. ") + " and ".join(map(str, numbers))


def _size_text(summary: dict | None, meta: dict, study: str) -> str:
    """'engine, R runs x D s per scenario' of a study folder."""
    if not summary:
        return "not run"
    scen = next(iter(summary.get("scenarios", {}).values()), {})
    runs = scen.get("runs", summary.get("runs_requested", "?"))
    dur = scen.get("duration_s", meta.get("sizes", {}).get(study, {}).get("duration"))
    return f"`{summary.get('engine', '?')}`, {runs} runs x {dur:g} s per scenario"


def _block(page: Path, name: str, body: str) -> None:
    """Replace the generated block ``name`` of ``page`` (it must have its markers)."""
    text = page.read_text()
    begin, end = f"<!-- render_results: begin {name} -->", f"<!-- render_results: end {name} -->"
    pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
    if not pattern.search(text):
        raise SystemExit(f"{page}: no block {begin} ... {end}")
    page.write_text(pattern.sub(lambda _: f"{begin}\n{body.rstrip()}\n{end}", text))


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("*", "\\*").replace("\n", " ")


def claims_block(out: Path, meta: dict) -> str:
    from momentum_highway.report.claims import evaluate_claims

    acc = _load(out / "access" / "summary.json")
    comb = _load(out / "combined" / "summary.json")
    engines = {"access": _size_text(acc, meta, "access"),
               "combined": _size_text(comb, meta, "combined")}
    lines = ["| # | the paper says | ours, with its 95 % interval | verdict | engine, size |",
             "|---|---|---|---|---|"]
    for i, c in enumerate(evaluate_claims(acc, comb), 1):
        where = engines["access" if c.key.startswith("access") else "combined"]
        lines.append(f"| {i} | {_cell(c.paper)} | {_cell(c.ours)} | **{c.verdict}** | "
                     f"{where} |")
    return "\n".join(lines) + "\n"


def figures_block(out: Path, figdir: Path, meta: dict) -> tuple[str, list[Path]]:
    from momentum_highway.plots.results import compact_png

    # The access figures at the paper's size: the access study's own in a paper-size run (the
    # traffic engine, 1000 runs x 1000 s per scenario), else the gate-level engine's
    # (`access_gate/`, which every size runs at the paper's size), else the study's own.
    order = ("access", "access_gate") if meta.get("size") == "paper" else ("access_gate",
                                                                          "access")
    folders = {"access": next((out / f for f in order
                               if (out / f / "access_share_C.png").is_file()), out / "access"),
               "combined": out / "combined"}
    written, lines = [], []
    for numbers, study, name, title, paper in PAPER_FIGURES:
        src = folders[study] / name
        if not src.is_file():
            continue
        summary = _load(src.parent / "summary.json")
        dst = figdir / (name if name.startswith(study) else f"{study}_{name}")
        written.append(compact_png(src, dst, MAX_BYTES))
        lines += [f"### The paper's {_figs(numbers)}: {title}", "",
                  f"![Ours beside the paper's {_figs(numbers)}](figures/{dst.name})", "",
                  f"*The paper's {_figs(numbers)} shows {paper}. Ours: `{src.parent.name}/"
                  f"{name}` of the run ({_size_text(summary, meta, study)}).*", ""]
    return "\n".join(lines), written


def validation_figures(validation: dict, figdir: Path) -> list[Path]:
    from momentum_highway.plots.results import plot_claims_grid, plot_engine_risk

    engines = list(validation["engines"])
    engine_of = validation.get("engine_of") or {}
    table = validation["scenarios"]
    size = f"{validation.get('runs', '?')} runs x {validation.get('duration', 0):g} s"
    sumo = [e for e in engines if engine_of.get(e, e).startswith("sumo")
            or e == validation.get("reference")]
    return [
        plot_engine_risk(table, engines, figdir / "engines_risk.png", engine_of=engine_of,
                         title=f"{validation.get('study', '')} study, every engine and actuation "
                               f"({size} per scenario, paired seeds; mean, 95 % CI)"),
        plot_claims_grid(validation.get("claims", {}), engines, figdir / "engines_claims.png",
                         travel_time_claims=validation.get("travel_time_claims"),
                         title=f"The paper's claims per engine:actuation ({size})"),
        plot_engine_risk(table, sumo, figdir / "sumo_risk.png", engine_of=engine_of,
                         title=f"SUMO beside the highway engine ({size} per scenario, paired "
                               "seeds; mean, 95 % CI)"),
    ]


def engines_block(validation: dict, source: str) -> str:
    size = f"{validation.get('runs', '?')} runs x {validation.get('duration', 0):g} s"
    return "\n".join([
        "![Risk per scenario and engine](figures/engines_risk.png)", "",
        f"*Risk to self and to others (m/s·s per vehicle on main, symlog scale) per scenario of "
        f"the combined study and per engine:actuation, mean and 95 % interval over {size} per "
        f"scenario (cut at 0), the same seeds in every engine (`{source}`).*", "",
        "![The claims matrix](figures/engines_claims.png)", "",
        "*The matrix of the paper's claims, a row per claim and a column per engine:actuation: "
        "green holds (intervals apart), yellow a tie (the order the paper states, intervals "
        "overlapping), orange a tie the other way, red fails.*", ""])


def sumo_block(validation: dict, source: str) -> str:
    size = f"{validation.get('runs', '?')} runs x {validation.get('duration', 0):g} s"
    return "\n".join([
        "![SUMO beside the highway engine](figures/sumo_risk.png)", "",
        f"*Risk to self and to others per scenario (m/s·s per vehicle on main, symlog scale): "
        f"the highway engine and each SUMO variant (IDM `sumo`, Krauss `sumo-krauss`, per speed "
        f"actuation), mean and 95 % interval (cut at 0) over {size} per scenario, paired seeds "
        f"(`{source}`). The claims matrix of the same runs, SUMO columns included, is on "
        "[Engines side by side](engines.md#figures).*", ""])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the folder `momentum-highway reproduce` wrote")
    parser.add_argument("--validation", type=Path, default=None,
                        help="a validation.json of `validate-engines` (default: "
                             "OUT/engines/validation.json)")
    parser.add_argument("--docs", type=Path, default=DOCS, help="the docs folder to write")
    args = parser.parse_args(argv)
    out, docs = args.out, args.docs
    if not out.is_dir():
        print(f"{out}: no such folder (run momentum-highway reproduce --out {out})",
              file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    figdir = docs / "results" / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    meta = _load(out / "reproduce.json") or {}
    pages = docs / "results"
    run = (f"`reproduce --size {meta.get('size', '?')}`, seed {meta.get('seed', '?')}, "
           f"regenerated by `{COMMAND}`")
    _block(pages / "reproduction.md", "run", f"From {run}.\n")
    _block(pages / "reproduction.md", "claims", claims_block(out, meta))
    text, written = figures_block(out, figdir, meta)
    _block(pages / "reproduction.md", "figures", text)
    vpath = args.validation or out / "engines" / "validation.json"
    validation = _load(vpath)
    if validation is not None:
        source = ("engines/validation.json" if args.validation is None
                  else "validate-engines' validation.json")
        written += validation_figures(validation, figdir)
        _block(pages / "engines.md", "figures", engines_block(validation, source))
        _block(pages / "sumo.md", "figures", sumo_block(validation, source))
    else:
        print(f"{vpath}: not found, engine figures left as they are", file=sys.stderr)
    for path in written:
        print(f"wrote {path} ({path.stat().st_size // 1000} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
