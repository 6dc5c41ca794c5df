"""The provenance a study analysis's metadata starts with: which study (its content hash)
and which MLRF rule (its preset name and resolved text)."""

from __future__ import annotations


def study_provenance(result) -> dict[str, str]:
    """``study_hash``, ``rule_name`` and ``rule`` of a result with the fields ``study_hash``,
    ``rule_name`` and ``rule_text``, as metadata strings."""
    return {
        "study_hash": result.study_hash,
        "rule_name": result.rule_name,
        "rule": result.rule_text,
    }
