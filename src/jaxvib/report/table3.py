"""The Table III report: result and metric tables, the whole search, Fig. 4 and REPORT.md.

Input is a :class:`jaxvib.analysis.table3_search.Table3Run`; REPORT.md is generated (numbers
from the run), the hand-written discussion is ``analysis.md`` beside it (included verbatim).
"""

from __future__ import annotations

from pathlib import Path

from jaxvib.analysis.table3 import eigenvalue_bounds
from jaxvib.report.markdown import md_table
from jaxvib.report.record import Column

TOP_READINGS = 5  # readings listed per sweep in the ranking table


def _csv(frame, path: Path, written: list) -> None:
    from jaxvib.store.atomic import write_text

    write_text(path, frame.to_csv(index=False, float_format="%.6g"))
    written.append(path)


def rule_notes(model, rules) -> list[str]:
    """One markdown bullet per evaluator rule: a preset's description, or what it tracks."""
    lines = []
    for rule in rules:
        if rule in model.presets:
            default = " (the default)" if rule == model.default_preset else ""
            preset = model.presets[rule]
            lines.append(f"- `{rule}`{default} = `{preset.rule}`: {preset.description}")
        elif rule.startswith("mac:"):
            lines.append(
                f"- `{rule}`: the mode `{rule[4:]}` picks at the appendix design, tracked "
                "by mass-weighted MAC"
            )
        else:
            lines.append(f"- `{rule}`")
    return lines


def search_section(run) -> list[str]:
    """The summary of the whole search and the ranking of readings per sweep."""
    s = run.summary
    table = s.assign(
        best=[
            f"`{r}` ({rd}, {f})"
            for r, rd, f in s[["best_rule", "best_reading", "best_formulation"]].values
        ],
        best_fixed_mode=[
            f"`{r}` ({rd}, {f})"
            for r, rd, f in s[["best_mode", "best_mode_reading", "best_mode_formulation"]].values
        ],
    )[
        [
            "sweep",
            "best",
            "best_mean_rel_err",
            "best_fixed_mode",
            "best_mode_mean_rel_err",
            "nearest_floor",
            "default_mean_rel_err",
        ]
    ]
    search = run.search
    n_candidates = search.groupby(["sweep", "reading", "formulation"]).size().iloc[0]
    lines = [
        "## The whole search",
        "",
        f"Per sweep, both readings of the stiffness rows and every formulation: every fixed "
        f"mode index and every body, DOF and group share rule at the thresholds "
        f"{', '.join(sorted({r.split('>=')[1] for r in search['rule'] if '>=' in r}))} "
        f"({n_candidates} spectrum readings), and the evaluator's rules (the presets and their "
        "MAC-tracked forms). Errors are the mean |relative error| over the sweep's points; a "
        "reading that finds no mode at some point is not ranked. `nearest_floor` picks, point "
        "by point, the model frequency closest to the paper's (a different mode per point "
        "allowed): no selection rule can do better. `default_mean_rel_err` is the default "
        f"rule `{run.default_rule}` at formulation {run.default_formulation}, the row labels' "
        "reading.",
        "",
        md_table(table, ".3f"),
        "",
        f"### The {TOP_READINGS} best readings per sweep",
        "",
    ]
    import pandas as pd

    cols = ["sweep", "reading", "formulation", "rule", "family", "mean_rel_err", "max_rel_err"]
    cols += ["pearson"]
    evaluated = run.metrics.assign(family="evaluator")[cols]
    every = pd.concat([search[cols], evaluated], ignore_index=True).dropna(subset=["mean_rel_err"])
    parts = [
        every[every["sweep"] == name].nsmallest(TOP_READINGS, "mean_rel_err")
        for name in run.summary["sweep"]
    ]
    lines += [md_table(pd.concat(parts), ".3f"), ""]
    return lines


def bounds_section(sweeps) -> list[str]:
    lines = [
        "## Can any eigenfrequency of eq. (7) produce the paper's stiffness and mass rows?",
        "",
        "Model-independent bounds (min-max / Hellmann-Feynman; see "
        "`jaxvib.analysis.table3.eigenvalue_bounds`): raising one spring from k1 to k2 keeps "
        "every ordered or tracked frequency within [f1, f1 sqrt(k2/k1)]; raising one mass from "
        "m1 to m2 keeps it within [f1 sqrt(m1/m2), f1]. Pairs of consecutive Table III rows "
        "that break them (`allowed` False) cannot come from one mode of any model of the form "
        "of eq. (1), (2), (7), whatever the other parameter values; only a jump to another "
        "mode can.",
        "",
    ]
    for sweep in sweeps.values():
        bounds = eigenvalue_bounds(sweep)
        if bounds is None:
            continue
        bad = int((~bounds["allowed"]).sum())
        lines += [f"### {sweep.name}: {bad} of {len(bounds)} steps break the bounds", ""]
        lines += [md_table(bounds, ".4g"), ""]
    return lines


def points_section(run, sweeps) -> list[str]:
    """Paper vs the best reading and the default, point by point."""
    import pandas as pd

    lines = ["## Per sweep: the paper, the best reading and the default, point by point", ""]
    for row in run.summary.itertuples(index=False):
        sweep = sweeps[row.sweep]
        best = run.curve(row.sweep, row.best_reading, row.best_formulation, row.best_rule)
        default = run.curve(
            row.sweep, sweep.default_reading, run.default_formulation, run.default_rule
        )
        frame = pd.DataFrame(
            {
                "value": sweep.values,
                "paper_hz": sweep.paper_hz,
                "best_hz": best,
                "best_rel_err": best / sweep.paper_hz - 1.0,
                "default_hz": default,
                "default_rel_err": default / sweep.paper_hz - 1.0,
            }
        )
        lines += [
            f"### {row.sweep} ({sweep.label}); best `{row.best_rule}` ({row.best_reading}, "
            f"{row.best_formulation}); default `{run.default_rule}`",
            "",
            md_table(frame, ".4g"),
            "",
        ]
    return lines


def write_table3_report(out: Path, run, model, sweeps, *, figure: bool = True) -> list[Path]:
    """results.csv, tables/<sweep>.csv, metrics.csv, search.csv, summary.csv, fig4.png and
    REPORT.md under ``out``; returns the paths written."""
    from jaxvib.report.fig4 import fig4
    from jaxvib.store.atomic import write_text

    out = Path(out)
    (out / "tables").mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    _csv(run.results, out / "results.csv", written)
    for name in sweeps:
        _csv(run.results[run.results["sweep"] == name], out / "tables" / f"{name}.csv", written)
    _csv(run.metrics, out / "metrics.csv", written)
    _csv(run.search, out / "search.csv", written)
    _csv(run.summary, out / "summary.csv", written)
    if figure:
        written.append(fig4(out / "fig4.png", run, model, sweeps))
    metrics = run.metrics[
        ["sweep", "reading", "rule", "formulation", "mean_rel_err", "max_rel_err", "pearson"]
        + ["pearson_note"]
    ]
    lines = [
        "# Table III and Fig. 4 of the paper, re-run with jaxvib",
        "",
        "Generated by `jaxvib table3` (equivalently `python experiments/table3/run.py`); do not "
        "edit by hand: the discussion lives in `analysis.md`, the numbers in `results.csv`, "
        "`metrics.csv`, `search.csv` and `summary.csv`. Every run uses the appendix design and "
        "changes only the swept input; nothing is fitted.",
        "",
        "## Rules run through the evaluator",
        "",
        *rule_notes(model, run.rules),
        "",
        *search_section(run),
        "## The evaluator's rules, every combination",
        "",
        md_table(metrics, ".3f"),
        "",
        *bounds_section(sweeps),
        *points_section(run, sweeps),
    ]
    analysis = out / "analysis.md"
    if analysis.exists():
        lines += ["", analysis.read_text().rstrip(), ""]
    written.append(write_text(out / "REPORT.md", "\n".join(lines) + "\n"))
    written.append(write_table3_record(out, run, model, figure=figure))
    return written


SUMMARY_COLUMNS = tuple(
    Column(name, unit)
    for name, unit in (
        ("sweep", ""), ("best_rule", ""), ("best_reading", ""), ("best_mean_rel_err", "1"),
        ("best_pearson", "1"), ("nearest_floor", "1"), ("default_mean_rel_err", "1"),
    )
)  # fmt: skip


def write_table3_record(out: Path, run, model, *, figure: bool) -> Path:
    """``record.json`` of a Table III re-run: the per-sweep summary shown, the others named
    (the per-sweep tables under ``tables/`` are not: a record names files of its folder)."""
    from jaxvib.report.record import Figure, Table, write_record

    summary = run.summary
    default = summary["default_mean_rel_err"]
    best = summary["best_mean_rel_err"]
    headline = (
        f"the default rule {run.default_rule} is off the paper's Table III by "
        f"{float(default.mean()):.1%} on average over {len(summary)} sweeps; the best reading "
        f"of each sweep by {float(best.mean()):.1%} (largest {float(best.max()):.1%}, "
        f"{summary.loc[best.idxmax(), 'sweep']})"
    )
    tables = [
        Table(
            "summary.csv",
            "per sweep: the best rule and reading found, the nearest-mode "
            "floor and the default rule's mean relative error to the paper",
            SUMMARY_COLUMNS,
        ),
        Table(
            "metrics.csv",
            "every (sweep, reading, rule, formulation): errors to the paper",
            (Column("sweep"), Column("reading"), Column("rule"), Column("mean_rel_err", "1")),
        ),
        Table("results.csv", "every computed point", (Column("sweep"),)),
        Table("search.csv", "the spectrum search", (Column("sweep"),)),
    ]
    figures = [Figure("fig4.png", f"Fig. 4 re-run with jaxvib (model {model.name}): the "
                      "paper's points, the other rules, and the default rule in its own "
                      "panel below")] if figure else []  # fmt: skip
    return write_record(out, "table3", headline, model=model.name, tables=tables,
                        figures=figures)  # fmt: skip
