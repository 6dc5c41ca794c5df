"""The reliability report: tables and figure (``tables``, re-exported here), its JSON object
(``to_json``) and everything its command writes, the record included (``files``)."""

from jaxvib.report.reliability.tables import (
    SORM_LIMITS,
    SYMBOL,
    importance_rows,
    method_entries,
    method_rows,
    recommended_name,
    region_rows,
    reliability_lines,
    reliability_png,
    write_reliability,
)

__all__ = [
    "SORM_LIMITS", "SYMBOL", "importance_rows", "method_entries", "method_rows",
    "recommended_name", "region_rows", "reliability_lines", "reliability_png",
    "write_reliability",
]  # fmt: skip
