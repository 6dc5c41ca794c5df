"""The store's view of a study, built here: the store takes plain values and never the study."""

from __future__ import annotations

from pathlib import Path

from jaxvib.store import PartSpec, RunSpec


def part_spec(study) -> PartSpec:
    """What every part of a run of ``study`` carries and is checked against."""
    return PartSpec(
        study_hash=study.content_hash(),
        model=study.model,
        formulation=study.formulation,
        rule=study.rule,
        seed=int(study.seed),
        inputs=tuple(study.varied_names),
        n_frequencies=int(study.n_frequencies),
        gradients=bool(study.gradients),
    )


def run_spec(study, out_dir: Path | str) -> RunSpec:
    """What opening and recording ``out_dir`` for a run of ``study`` needs; the TOML recorded
    is the study's with ``output_dir`` set to that directory."""
    here = study
    if str(study.output_dir) != str(out_dir):
        here = study.replace(output_dir=str(out_dir))
    part = part_spec(study)

    def hash_at(n_samples: int) -> str:
        if study.prefix_stable or n_samples == study.n_samples:
            return part.study_hash
        return study.replace(n_samples=n_samples).content_hash()

    return RunSpec(
        part=part,
        n_samples=int(study.n_samples),
        chunk_size=int(study.chunk_size),
        design=study.design,
        study_toml=here.to_toml(),
        growth_refusal=study.growth_refusal,
        hash_at=hash_at,
    )
