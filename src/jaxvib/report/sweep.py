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
