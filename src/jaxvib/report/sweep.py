"""The text table of a one-at-a-time sweep (``jaxvib sweep``)."""

from __future__ import annotations


def sweep_lines(results, k: int) -> list[str]:
    """One block per :class:`jaxvib.analysis.sweep.SweepResult` (one per formulation)."""
    lines = []
    for result in results:
        targets = ", ".join(f"{t}{o:+g}" if o else t for t, o in result.targets.items())
        lines.append(
            f"sweep of {result.name} (sets {targets}); formulation {result.formulation}, "
            f"rule {result.rule_name or result.rule} = {result.rule}"
        )
        head = " ".join(f"{'f' + str(j + 1):>8}" for j in range(k))
        lines.append(
            f"{'value':>12}  {'MLRF Hz':>9} {'mode':>4} {'share':>5}  {'label':<36} "
            f"{'status':<8} {head}"
        )
        for row in result.rows():
            freqs = " ".join(f"{row[f'f{j + 1}_hz']:8.3f}" for j in range(k))
            share = row.get("dominance", float("nan"))
            share = f"{share:5.2f}" if share == share else f"{'-':>5}"
            lines.append(
                f"{row['value']:12.6g}  {row['mlrf_hz']:9.4f} {row['mlrf_mode']:>4} {share}  "
                f"{row['mlrf_label'][:36]:<36} {row['status']:<8} {freqs}"
            )
    return lines


def sweep_png(results, path, *, log_x: bool = False):
    """The sweep curve: MLRF (Hz) against the swept input, one line per formulation.

    Points whose status is not usable (:func:`jaxvib.status.usable`: ok and mixed are)
    are drawn as open markers and named in the legend, so a gap or a jump in the curve is
    explained where it is; ``log_x`` for a geometric sweep."""
    import numpy as np

    from jaxvib.report.figure import pyplot, save_figure
    from jaxvib.status import usable

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    first = results[0]
    for result in results:
        order = np.argsort(result.values)
        x, y = result.values[order], result.mlrf_hz[order]
        ok = usable(result.status[order])
        (line,) = ax.plot(
            x, np.where(ok, y, np.nan), marker=".", label=f"formulation {result.formulation}"
        )
        if not ok.all():
            ax.plot(
                x[~ok], y[~ok], "o", mfc="none", color=line.get_color(),
                label=f"{result.formulation}: status not usable ({int((~ok).sum())})",
            )  # fmt: skip
    if log_x:
        ax.set_xscale("log")
    targets = ", ".join(first.targets)
    ax.set_xlabel(f"{first.name} (SI units; sets {targets})")
    ax.set_ylabel("MLRF (Hz)")
    ax.set_title(f"MLRF along a sweep of {first.name}; rule {first.rule_name or first.rule}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
