"""A results directory of made-up rows written by the store's own writer (no JAX): for tests
of readers and summaries at sizes no test could compute."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxvib import store
from jaxvib.driver.spec import part_spec, run_spec
from jaxvib.status import Status


def fake_outputs(study, start: int, stop: int) -> tuple[dict, dict, np.ndarray]:
    """(inputs, outputs, gradient) of rows start..stop-1: MLRF 1 + (id mod 1000)/1000 Hz;
    every 7th row mass_not_pd, every 11th (not 7th) mixed."""
    ids = np.arange(start, stop)
    n = stop - start
    inputs = {name: ids * 10.0 + j for j, name in enumerate(study.varied_names)}
    status = np.zeros(n, dtype=np.int8)
    status[ids % 11 == 0] = Status.MIXED
    status[ids % 7 == 0] = Status.MASS_NOT_PD
    bad = status == Status.MASS_NOT_PD
    outputs = {
        "mlrf_hz": np.where(bad, np.nan, 1.0 + (ids % 1000) / 1000.0),
        "mlrf_mode": np.where(bad, -1, 15).astype(np.int32),
        "mlrf_label": np.full(n, "frame pitch", dtype=object),
        "mlrf_frame_share": np.full(n, 0.5),
        "status": status,
        "frequencies_hz": np.tile(np.arange(1.0, study.n_frequencies + 1.0), (n, 1)),
    }
    gradient = np.tile(ids[:, None] * 1e-3, (1, len(study.varied_names)))
    return inputs, outputs, gradient


def write_fake_run(study, out: Path) -> Path:
    """Every chunk of ``study`` written into ``out`` with a manifest, as a run leaves it."""
    prepared = store.open_run(run_spec(study, out), out)
    try:
        for chunk, lo, hi in store.plan_chunks(study.n_samples, study.chunk_size):
            inputs, outputs, gradient = fake_outputs(study, lo, hi)
            table = store.rows_table(part_spec(study), lo, inputs, outputs, gradient)
            store.write_part(
                out, chunk, table, store.part_metadata(part_spec(study), chunk, lo, hi)
            )
        store.finalize(prepared)
    finally:
        prepared.close()
    return Path(out)
