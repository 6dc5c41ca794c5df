"""One JAX CPU device per core: how jaxvib.configure() asks for them, and that splitting a
batch over them changes no bit of any row."""

from __future__ import annotations

import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from jaxvib.evaluate import BatchEvaluator
from jaxvib.evaluate.devices import fetch
from jaxvib.study import default_study


def _devices_in_fresh_process(value: str | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "JAXVIB_CPU_DEVICES"}
    if value is not None:
        env["JAXVIB_CPU_DEVICES"] = value
    code = "import jaxvib, jax; jaxvib.configure(); print(jax.local_device_count())"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)


@pytest.mark.parametrize("value, count", [("2", 2), ("1", 1)])
def test_cpu_devices_follow_the_environment(value, count):
    out = _devices_in_fresh_process(value)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.split()[-1]) == count


def test_a_bad_device_count_is_refused_naming_the_variable():
    out = _devices_in_fresh_process("two")
    assert out.returncode != 0
    assert "JAXVIB_CPU_DEVICES must be an integer >= 1; got 'two'" in out.stderr


def test_a_user_who_started_jax_first_keeps_their_devices():
    code = (
        "import jax, jax.numpy as jnp; jnp.ones(1).block_until_ready(); "
        "import jaxvib; jaxvib.configure(); print(jax.local_device_count())"
    )
    env = {**os.environ, "JAXVIB_CPU_DEVICES": "2"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.split()[-1]) == 1


@pytest.mark.skipif(jax.local_device_count() < 2, reason="one device in this process")
@pytest.mark.parametrize(
    "model, rule, gradients", [("halfcar", "body-pitch-mac", False), ("howitzer", None, True)]
)
def test_rows_split_over_devices_equal_the_one_device_rows(model, rule, gradients):
    """A batch split over the devices and the same batch on one device in one call: every
    output bit for bit. The half-car with its tracked rule (the tracking scores are compared
    too) and the howitzer's default study with gradients (its squared forms' products, which a
    program partitioned over the devices summed in another order)."""
    study = default_study(model).replace(n_samples=256, chunk_size=256, gradients=gradients)
    if rule:
        study = study.replace(rule=rule)
    fn = BatchEvaluator(study)._compiled.program
    assert fn.devices >= 2 and fn.split
    x = study.sample_inputs(0, 256)
    p = {k: np.float64(v) for k, v in study.parameters.items()}
    force = np.full(256, -1, dtype=np.int32)
    out = fn(x, p, force)
    assert len(out.parts) == fn.devices
    split = fetch(out)
    plain = jax.device_get(fn.plain(x, p, force))
    leaves = zip(jax.tree_util.tree_leaves(split), jax.tree_util.tree_leaves(plain), strict=True)
    for a, b in leaves:
        assert np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


@pytest.mark.parametrize("model", ["howitzer", "halfcar", "flexframe"])
def test_fixed_parameters_placed_once_are_never_stale(model):
    """The shared parameters are placed on the devices once and reused while they hold the
    same values; one compiled batch called with other fixed values (as a sweep of a fixed
    parameter does) gets rows of those values, alternating, equal to each set's rows computed
    alone."""
    from jaxvib.evaluate.pieces import run

    study = default_study(model).replace(n_samples=64, chunk_size=64, gradients=False)
    fn = BatchEvaluator(study)._compiled.program
    x = study.sample_inputs(0, 64)
    force = np.full(64, -1, dtype=np.int32)
    nominal = {k: np.float64(v) for k, v in study.parameters.items()}
    name = next(k for k in sorted(nominal) if k not in study.varied_names and nominal[k] > 0)
    other = {**nominal, name: np.float64(nominal[name] * 1.5)}
    assert fn.shared(dict(nominal)) is fn.shared(dict(nominal))
    assert fn.shared(other) is not fn.shared(nominal)
    alone = {id(p): run(fn, x, p, 64, force)["frequencies_hz"] for p in (nominal, other)}
    assert not np.array_equal(alone[id(nominal)], alone[id(other)])
    for p in (nominal, other, nominal, other):
        np.testing.assert_array_equal(run(fn, x, p, 64, force)["frequencies_hz"], alone[id(p)])
