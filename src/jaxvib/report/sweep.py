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
        lines.append(f"{'value':>12}  {'MLRF Hz':>9} {'mode':>4}  {'label':<40} {head}")
        for row in result.rows():
            freqs = " ".join(f"{row[f'f{j + 1}_hz']:8.3f}" for j in range(k))
            lines.append(
                f"{row['value']:12.6g}  {row['mlrf_hz']:9.4f} {row['mlrf_mode']:>4}  "
                f"{row['mlrf_label'][:40]:<40} {freqs}"
            )
    return lines
