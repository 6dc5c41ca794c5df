"""Scratch benchmark for issue 11: which changes to the evaluator pay, with numbers.

Run:  python benchmarks/levers.py [--n 4096] [--rounds 12] [--only NAME,...]

Each lever is a variant of the evaluator's per-design function, written here (the evaluator
itself is not edited), compiled as ``jit(vmap(...))`` on the same designs of the default study,
checked against the current evaluator (``jaxvib.evaluate.make_evaluator``) and timed
round-robin with the current one (best of ``--rounds``), so the ratios hold on a shared machine:

1. ``diag``: the absolute formulation's diagonal M makes the Cholesky reduction a scaling,
   A = D^-1/2 K D^-1/2 (compared on that formulation);
   ``inv``: Cholesky, then L^-1 once (one triangular solve against I) and matmuls;
2. ``energy-grad``: the MLRF gradient without differentiating the Hessian assembly:
   x^T (dK - lambda dM) x = d/dtheta [2 V(x; theta) - 2 lambda T(x; theta)] at fixed (x, lambda),
   one reverse pass through the energies at the solved modes;
   ``nosym``: ``eigh(symmetrize_input=False)`` on the already symmetrised A;
3. ``restricted``: entries of M and K that no varied input moves are assembled once per study;
   per design only the Hessian block of the DOFs some varied entry touches;
4. ``lean-shares``: the DOF shares (and, for rules that do not read them, the body energy
   shares) of the selected mode only, not of all 23;
5. ``callback``: numpy/LAPACK ``eigh`` through ``jax.pure_callback`` (vmap_method=broadcast_all);
6. batch size of the BatchEvaluator (256 .. 4096);
7. two XLA host devices in one process (``--xla_force_host_platform_device_count=2``,
   ``shard_map`` over the batch), in a child process.

Since levers 2 (``inv``), ``energy-grad`` and ``lean-shares`` landed in the evaluator,
``lever_evaluator`` with no options is the evaluator as it was before them (the baseline the
levers were measured against), not today's ``make_evaluator``; the "current" rows time the
real evaluator, and the remaining open lever is ``restricted``.

Correctness: eigenvalues/frequencies, mlrf_hz, gradients within 1e-12 of the current results
(relative to each quantity's largest magnitude in the batch; the per-element relative error is
printed too), and status, mode, top-2 DOFs identical.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import throughput as tp  # noqa: E402

TOL = 1e-12


def lever_evaluator(model, *, formulation, rule, n_frequencies, inputs, reduce="chol",
                    grad="reverse", assembly=None, shares="all", eigh="jax"):  # fmt: skip
    """A copy of ``make_evaluator``'s per-design function with the levers as options.

    ``reduce``: chol (as now) | inv | diag; ``grad``: reverse (as now) | energy | none;
    ``assembly``: None (as now) or a callable(full) -> (M, K); ``shares``: all | lean;
    ``eigh``: jax | callback. With grad="reverse" only reduce="chol", eigh="jax" (the custom
    JVP of ``generalized_eigh``) are allowed.
    """
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.scipy.linalg import solve_triangular

    from jaxvib.assemble import mass_stiffness
    from jaxvib.evaluate.one import CLUSTER_RTOL, apply_inputs, unstable_tolerance
    from jaxvib.mlrf import select_mode
    from jaxvib.modal import Modes, body_shares, frequencies_hz, generalized_eigh
    from jaxvib.store.status import Status

    if grad == "reverse" and (reduce != "chol" or eigh != "jax"):
        raise ValueError("reverse-mode gradients need the custom JVP of generalized_eigh")
    targets = {name: dict(t) for name, t in inputs.items()}
    frame = jnp.asarray([float(b in model.frame_bodies) for b in model.bodies])
    tol = unstable_tolerance(model.n_dof)
    n = model.n_dof

    def sym_eigh(a):
        if eigh == "jax":
            return jnp.linalg.eigh(a)
        if eigh == "nosym":  # a is symmetrised already: eigh's own 0.5 (a + a^T) is a no-op
            return jnp.linalg.eigh(a, symmetrize_input=False)
        if eigh == "evr":  # the round-off floor: another LAPACK driver, one matrix at a time
            shapes = (
                jax.ShapeDtypeStruct(a.shape[:-1], a.dtype),
                jax.ShapeDtypeStruct(a.shape, a.dtype),
            )
            return jax.pure_callback(_evr, shapes, a, vmap_method="broadcast_all")
        shapes = (
            jax.ShapeDtypeStruct(a.shape[:-1], a.dtype),
            jax.ShapeDtypeStruct(a.shape, a.dtype),
        )
        return jax.pure_callback(np.linalg.eigh, shapes, a, vmap_method="broadcast_all")

    def eigenpairs(m, k):
        if reduce == "chol" and eigh == "jax":
            return generalized_eigh(m, k)
        if reduce == "diag":
            s = 1.0 / jnp.sqrt(jnp.diagonal(m))
            lam, y = sym_eigh(s[:, None] * k * s[None, :])
            return lam, s[:, None] * y
        chol = jnp.linalg.cholesky(m)
        if reduce == "chol":
            a = solve_triangular(chol, solve_triangular(chol, k, lower=True).T, lower=True)
            lam, y = sym_eigh(0.5 * (a + a.T))
            return lam, solve_triangular(chol.T, y, lower=False)
        linv = solve_triangular(chol, jnp.eye(n), lower=True)
        a = linv @ k @ linv.T
        lam, y = sym_eigh(0.5 * (a + a.T))
        return lam, linv.T @ y

    def solve(x, p):
        full = apply_inputs(targets, x, p)
        if assembly is None:
            m, k = mass_stiffness(model, full, formulation=formulation)
        elif isinstance(assembly, tuple):  # the patch's form: base from p, unbatched in vmap
            dofs_m, dofs_k, x_ref = assembly
            base = mass_stiffness(model, apply_inputs(targets, x_ref, p), formulation=formulation)
            m, k = assembled_blocks(model, full, base, formulation, dofs_m, dofs_k)
        else:
            m, k = assembly(full)
        lam, xs = eigenpairs(m, k)
        xs = jax.lax.stop_gradient(xs)
        ms = jax.lax.stop_gradient(m)
        if shares == "all":
            dof = xs * (ms @ xs)
        else:  # only what select_mode reads for body rules; the top-2 DOFs come later
            dof = jnp.zeros((n, n))
        if shares == "lean" and rule.kind != "share":  # only the selected mode's, later
            bodies = jnp.zeros((len(model.bodies), n))
        else:
            bodies = body_shares(model, jax.lax.stop_gradient(full), xs, formulation=formulation)
        modes = Modes(lam, frequencies_hz(lam), xs, dof, bodies, jnp.all(jnp.isfinite(lam)))
        sel = select_mode(rule, modes, m)
        index = sel.index.astype(jnp.int32)
        f = jax.lax.stop_gradient(modes.frequencies_hz)
        rel = jnp.abs(f - f[index]) / jnp.abs(f[index])
        in_cluster = rel <= CLUSTER_RTOL
        weights = in_cluster / jnp.sum(in_cluster)
        return weights @ modes.frequencies_hz, (modes, ms, index, sel.found, sel, rel, in_cluster,
                                                weights)  # fmt: skip

    def energy_gradient(x, p, modes, weights):
        lam = jax.lax.stop_gradient(modes.eigenvalues)
        c = weights / (4.0 * jnp.pi * jnp.sqrt(jnp.abs(lam)))  # d f_i / d lambda_i

        def g(xx):
            full = apply_inputs(targets, xx, p)
            v = jax.vmap(lambda q: model.potential(q, full), in_axes=1)(modes.shapes)
            t = jax.vmap(lambda q: jnp.sum(model.kinetic_terms(q, full, formulation)),
                         in_axes=1)(modes.shapes)  # fmt: skip
            return jnp.sum(c * 2.0 * (v - lam * t))

        return jax.grad(g)(x)

    def evaluate_one(x, p):
        if grad == "reverse":
            (_, aux), g = jax.value_and_grad(solve, has_aux=True)(x, p)
        else:
            _, aux = solve(x, p)
        modes, m, index, found, sel, rel, in_cluster, weights = aux
        if grad == "energy":
            g = energy_gradient(x, p, modes, weights)
        lam = modes.eigenvalues
        lam_max = jnp.max(jnp.abs(lam))
        unstable = (lam[0] < -tol * lam_max) | ~(lam[index] > tol * lam_max)
        chosen = jnp.where(sel.ambiguous, int(Status.AMBIGUOUS), int(Status.OK))
        status = jnp.where(found, chosen, int(Status.NO_MODE))
        status = jnp.where(unstable, int(Status.UNSTABLE), status)
        status = jnp.where(~modes.ok, int(Status.SOLVE_FAILED), status).astype(jnp.int8)
        good = status == int(Status.OK)
        col = modes.shapes[:, index]
        column = col * (m @ col) if shares == "lean" else modes.dof_shares[:, index]
        top_shares, top_dofs = jax.lax.top_k(column, 2)
        if shares == "lean" and rule.kind != "share":
            energy = model.kinetic_terms(col, jax.lax.stop_gradient(apply_inputs(targets, x, p)),
                                         formulation)  # fmt: skip
            selected_bodies = energy / jnp.sum(energy)
        else:
            selected_bodies = modes.body_shares[:, index]
        gap = jnp.min(jnp.where(jnp.arange(lam.shape[0]) == index, jnp.inf, rel))
        out = {
            "frequencies_hz": jnp.where(
                modes.ok,
                jnp.where(jnp.abs(lam) <= tol * lam_max, 0.0, modes.frequencies_hz)[:n_frequencies],
                jnp.nan,
            ),
            "mlrf_hz": jnp.where(good, modes.frequencies_hz[index], jnp.nan),
            "mlrf_mode": index,
            "mlrf_top_dofs": top_dofs.astype(jnp.int32),
            "mlrf_top_shares": top_shares,
            "mlrf_frame_share": jnp.where(modes.ok, frame @ selected_bodies, jnp.nan),
            "mlrf_gap": jnp.where(modes.ok, gap, jnp.nan),
            "mlrf_cluster": jnp.where(modes.ok, jnp.sum(in_cluster), 0).astype(jnp.int8),
            "mlrf_mac": sel.mac,
            "mlrf_mac_margin": sel.margin,
            "track_scores": sel.scores,
            "track_injective": sel.injective,
            "status": status,
        }
        if grad != "none":
            out["grad"] = {k: jnp.where(good, v, jnp.nan) for k, v in g.items()}
        return out

    return evaluate_one


def _evr(a):
    import numpy as np
    import scipy.linalg

    flat = a.reshape(-1, *a.shape[-2:])
    pairs = [scipy.linalg.eigh(m, driver="evr") for m in flat]
    lam = np.stack([w for w, _ in pairs]).reshape(a.shape[:-1])
    return lam, np.stack([v for _, v in pairs]).reshape(a.shape)


def labels(model, dofs, shares):
    """The mode label of each design, as the batch evaluator writes it."""
    from jaxvib.modal import label_from_top

    return [label_from_top(model, int(d[0]), int(d[1]), s[0], s[1]) for d, s in
            zip(dofs, shares, strict=True)]  # fmt: skip


def restricted_assembly(model, formulation, targets, p, x):
    """(assembly(full) -> (M, K), info): constant entries once, the varied DOF block per design.

    The entries some varied input moves are found from the Jacobian of (M, K) by the inputs at
    three designs of the batch (a polynomial entry whose derivative vanishes at three random
    points is constant); every other entry is taken from the assembly at the first design.
    """
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxvib.assemble import mass_stiffness
    from jaxvib.evaluate import apply_inputs

    def assembled(xi):
        return mass_stiffness(model, apply_inputs(targets, xi, p), formulation=formulation)

    jac = jax.jit(jax.jacfwd(assembled))
    moving = [np.zeros((model.n_dof,) * 2, bool) for _ in range(2)]
    for i in (0, len(next(iter(x.values()))) // 2, -1):
        d = jac({k: jnp.float64(v[i]) for k, v in x.items()})
        for j in range(2):
            moving[j] |= np.any([np.asarray(v) != 0 for v in d[j].values()], axis=0)
    sets = [np.flatnonzero(mv.any(axis=0) | mv.any(axis=1)) for mv in moving]
    m0, k0 = jax.jit(assembled)({k: jnp.float64(v[0]) for k, v in x.items()})
    n = model.n_dof

    def block(energy, dofs):
        idx = jnp.asarray(dofs)

        def e(qs):
            return energy(jnp.zeros(n).at[idx].set(qs))

        return jax.jacfwd(jax.jacfwd(e))(jnp.zeros(len(dofs)))

    def assembly(full):
        def kinetic(qd):
            return jnp.sum(model.kinetic_terms(qd, full, formulation))

        out = []
        for base, energy, dofs in ((m0, kinetic, sets[0]), (k0, lambda q: model.potential(q, full),
                                                               sets[1])):  # fmt: skip
            ix = np.ix_(dofs, dofs)
            out.append(base.at[ix].set(block(energy, dofs)))
        return tuple(out)

    info = {"M_block": len(sets[0]), "K_block": len(sets[1]), "n_dof": n, "sets": sets}
    return assembly, info


def assembled_blocks(model, full, base, formulation, dofs_m, dofs_k):
    """(M, K): ``base`` (assembled at another design with the same fixed parameters) with the
    rows and columns ``dofs_m`` / ``dofs_k`` re-assembled at ``full`` (the patch's form)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    n = model.n_dof

    def block(energy, dofs):
        idx = jnp.asarray(dofs)
        return jax.jacfwd(jax.jacfwd(lambda qs: energy(jnp.zeros(n).at[idx].set(qs))))(
            jnp.zeros(len(dofs))
        )

    def kinetic(qd):
        return jnp.sum(model.kinetic_terms(qd, full, formulation))

    def potential(q):
        return model.potential(q, full)

    m = base[0].at[np.ix_(dofs_m, dofs_m)].set(block(kinetic, dofs_m))
    k = base[1].at[np.ix_(dofs_k, dofs_k)].set(block(potential, dofs_k))
    return m, k


def compare(ref: dict, new: dict) -> dict:
    """Max differences of ``new`` against ``ref`` (numpy trees of the same keys)."""
    import numpy as np

    res = {}
    for key in ("frequencies_hz", "mlrf_hz", "mlrf_frame_share", "mlrf_gap"):
        a, b = np.asarray(ref[key], float), np.asarray(new[key], float)
        same_nan = bool(np.array_equal(np.isnan(a), np.isnan(b)))
        ok = ~np.isnan(a) & ~np.isnan(b)
        scale = np.nanmax(np.abs(a)) if ok.any() else 1.0
        res[key] = (float(np.max(np.abs(a - b)[ok]) / scale) if ok.any() else 0.0, same_nan)
    res["mlrf_label"] = sum(a != b for a, b in zip(ref["labels"], new["labels"], strict=True))
    for key in ("status", "mlrf_mode", "mlrf_cluster"):
        res[key] = int(np.sum(np.any(np.asarray(ref[key]) != np.asarray(new[key]),
                                     axis=tuple(range(1, np.ndim(ref[key]))))))  # fmt: skip
    if "grad" in ref and "grad" in new:
        worst, worst_elem = 0.0, 0.0
        for name, a in ref["grad"].items():
            a, b = np.asarray(a), np.asarray(new["grad"][name])
            ok = ~np.isnan(a)
            scale = np.max(np.abs(a[ok]))
            worst = max(worst, float(np.max(np.abs(a - b)[ok]) / scale))
            big = ok & (np.abs(a) > 1e-6 * scale)
            worst_elem = max(worst_elem, float(np.max(np.abs(a - b)[big] / np.abs(a[big]))))
        res["grad"] = (worst, worst_elem)
    return res


DISCRETE = ("status", "mlrf_mode", "mlrf_label", "mlrf_cluster")
FLOATS = ("frequencies_hz", "mlrf_hz", "mlrf_frame_share", "mlrf_gap")


# The floor is one sample of the round-off spread (another backward-stable eigensolver); a
# change of evaluation order lands anywhere within a few times it.
FLOOR_FACTOR = 10.0


def passes(res: dict, floor: dict | None = None) -> bool:
    """Every float within TOL (or, given ``floor``, within FLOOR_FACTOR x the round-off
    floor's own difference where that is larger) and no discrete difference."""

    def limit(key):
        return max(TOL, FLOOR_FACTOR * floor[key][0]) if floor is not None else TOL

    ok = all(res[k][0] <= limit(k) and res[k][1] for k in FLOATS)
    ok &= all(res[k] == 0 for k in DISCRETE)
    return ok and ("grad" not in res or res["grad"][0] <= limit("grad"))


def compiled(fn, p):
    import jax

    return jax.jit(jax.vmap(lambda xi: fn(xi, p)))


def run_all(x_all, fn_of, rounds):
    """Time each compiled function over x_all in batches of 1024, round-robin."""
    fns = [lambda f=f: tp.batched(f, x_all) for f in fn_of]
    return tp.race(fns, rounds)


def evaluator_levers(study, x, rounds: int) -> list:
    """Rows (lever, formulation, us/sample, x current, check) for one formulation."""
    import jax
    import jax.numpy as jnp

    from jaxvib.evaluate import make_evaluator
    from jaxvib.mlrf import bind, parse_rule
    from jaxvib.models import get_model

    model = get_model(study.model)
    form = study.formulation
    targets = {v.name: dict(v.targets) for v in study.varied}
    rule = bind(parse_rule(study.rule, model), model, study.parameters, formulation=form)
    p = {k: jnp.float64(v) for k, v in study.parameters.items()}
    common = dict(formulation=form, rule=rule, n_frequencies=study.n_frequencies, inputs=targets)
    restricted, info = restricted_assembly(model, form, targets, p, x)
    variants = {
        "current (make_evaluator, gradients)": None,
        "pre-lever pipeline (this script)": {},
        "reduce=inv (L^-1 once, matmuls)": {"grad": "energy", "reduce": "inv"},
        "grad=energy (no Hessian differentiation)": {"grad": "energy"},
        f"assembly=restricted (M {info['M_block']}, K {info['K_block']} of {info['n_dof']} "
        "DOFs per design)": {"grad": "energy", "assembly": restricted},
        "assembly=blocks (as restricted, base from p inside the jit: the patch's form)": {
            "grad": "energy",
            "assembly": (
                tuple(info["sets"][0]),
                tuple(info["sets"][1]),
                {k: float(v[0]) for k, v in x.items()},
            ),
        },  # fmt: skip
        "shares=lean (DOF and, unless a share rule, body shares of the selected mode only)": {
            "grad": "energy",
            "shares": "lean",
        },
        "eigh=callback (numpy batched eigh)": {"grad": "energy", "eigh": "callback"},
        "eigh=nosym (symmetrize_input=False)": {"grad": "energy", "reduce": "inv", "eigh": "nosym"},
    }
    if form == "absolute":
        variants["reduce=diag (D^-1/2 K D^-1/2)"] = {"grad": "energy", "reduce": "diag"}
    best = {"grad": "energy", "assembly": restricted, "shares": "lean", "eigh": "nosym"}
    best["reduce"] = "diag" if form == "absolute" else "inv"
    variants["combined: energy grad, restricted, lean, nosym, " + best["reduce"]] = best
    variants["no gradients (current, for the gradient cost)"] = "plain"
    fns, names = [], []
    for name, opts in variants.items():
        if opts is None:
            f = make_evaluator(model, gradients=True, **common)
        elif opts == "plain":
            f = make_evaluator(model, gradients=False, **common)
        else:
            f = lever_evaluator(model, **common, **opts)
        names.append(name)
        fns.append(compiled(f, p))
    # the round-off floor (not timed): the current pipeline with another LAPACK eigensolver
    floor_fn = compiled(lever_evaluator(model, **common, grad="energy", reduce="inv",
                                        eigh="evr"), p)  # fmt: skip
    first = {k: v[: tp.BATCH] for k, v in x.items()}
    outs = [jax.device_get(f(first)) for f in fns + [floor_fn]]
    for o in outs:
        o["labels"] = labels(model, o["mlrf_top_dofs"], o["mlrf_top_shares"])
    checks = [compare(outs[0], o) for o in outs]
    floor = checks.pop()
    walls = run_all(x, fns, rounds)
    seconds = list(tp.CPU_TIMES)  # process CPU time: the work, whatever share of cores we got
    n = len(next(iter(x.values())))
    rows = [("round-off floor: syevr instead of syevd (not timed)", form, float("nan"),
             float("nan"), float("nan"), floor, passes(floor), True)]  # fmt: skip
    for name, t, w, chk in zip(names, seconds, walls, checks, strict=True):
        rows.append((name, form, t / n * 1e6, seconds[0] / t, walls[0] / w, chk, passes(chk),
                     passes(chk, floor)))  # fmt: skip
    return rows


def batch_size_rows(study, x, rounds: int) -> list:
    from jaxvib.evaluate import BatchEvaluator

    sizes = (256, 512, 1024, 2048, 4096)
    evs = []
    for b in sizes:
        ev = BatchEvaluator(study, batch_size=b)
        ev({k: v[:b] for k, v in x.items()})
        evs.append(ev)
    tp.race([lambda ev=ev: ev(x) for ev in evs], rounds)
    seconds = list(tp.CPU_TIMES)
    n = len(next(iter(x.values())))
    ref = seconds[sizes.index(1024)]
    return [(b, t / n * 1e6, ref / t) for b, t in zip(sizes, seconds, strict=True)]


def child_devices(n: int, rounds: int) -> None:
    """In a process with 2 host devices: one-device jit (batches of 1024) vs shard_map over
    both devices (batches of 2048, 1024 per device); are the first 1024 rows bit-identical?"""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    from jaxvib.evaluate import make_evaluator
    from jaxvib.mlrf import bind, parse_rule
    from jaxvib.models import get_model
    from jaxvib.study import default_study

    study = default_study().replace(n_samples=n)
    model = get_model(study.model)
    rule = bind(parse_rule(study.rule, model), model, study.parameters,
                formulation=study.formulation)  # fmt: skip
    targets = {v.name: dict(v.targets) for v in study.varied}
    p = {k: jnp.float64(v) for k, v in study.parameters.items()}
    ev = make_evaluator(model, formulation=study.formulation, rule=rule, inputs=targets,
                        n_frequencies=study.n_frequencies, gradients=True)  # fmt: skip
    x = study.sample_inputs(0, n)
    single = jax.jit(jax.vmap(lambda xi: ev(xi, p)))
    mesh = Mesh(np.array(jax.devices()[:2]), ("d",))
    spec = NamedSharding(mesh, PartitionSpec("d"))
    sharded = jax.jit(
        jax.shard_map(
            jax.vmap(lambda xi: ev(xi, p)),
            mesh=mesh,
            in_specs=PartitionSpec("d"),
            out_specs=PartitionSpec("d"),
        )
    )
    del spec
    b = 2 * tp.BATCH  # one batch of 1024 per device, as the evaluator's fixed pieces
    one = jax.device_get(tp.batched(single, {k: v[: tp.BATCH] for k, v in x.items()}))
    two = jax.device_get(sharded({k: v[:b] for k, v in x.items()}))
    two = jax.tree_util.tree_map(lambda a: np.asarray(a)[: tp.BATCH], two)
    same = all(np.array_equal(np.asarray(a), np.asarray(c), equal_nan=True)
               for a, c in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(two),
                               strict=True))  # fmt: skip
    t0, w0 = os.times(), time.perf_counter()
    seconds = tp.race([lambda: tp.batched(single, x), lambda: tp.batched(sharded, x, b)],
                      rounds)  # fmt: skip
    t1 = os.times()
    cpu = (t1.user + t1.system) - (t0.user + t0.system)
    wall = time.perf_counter() - w0
    print(json.dumps({"devices": len(jax.devices()), "single_us": seconds[0] / n * 1e6,
                      "sharded_us": seconds[1] / n * 1e6, "bit_identical": same,
                      "cores_during": cpu / wall}))  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=4096, help="designs (a multiple of 1024)")
    parser.add_argument("--rounds", type=int, default=12, help="best of this many rounds")
    parser.add_argument("--only", default="evaluator,absolute,batch,devices")
    parser.add_argument("--child-devices", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child_devices:
        child_devices(args.n, args.rounds)
        return
    from jaxvib.study import default_study

    only = set(args.only.split(","))
    print("machine:", json.dumps(tp.machine()))
    study = default_study().replace(n_samples=args.n)
    x = study.sample_inputs(0, args.n)
    print(f"default study, first {args.n} designs, rule {study.rule!r}; best of {args.rounds} "
          "rounds, round-robin; check: max |new - current| / max |current| <= 1e-12")  # fmt: skip
    forms = [f for f in (study.formulation, "absolute") if f == study.formulation or
             "absolute" in only]  # fmt: skip
    if "evaluator" in only or "absolute" in only:
        print(
            "\n| lever | formulation | CPU us/sample | x current (CPU) | x current (wall) | max "
            "rel. diff (f, mlrf, grad; grad per element) | status/mode/label/cluster diffs | "
            "check |\n|---|---|---:|---:|---:|---|---|---|"
        )
        for form in dict.fromkeys(forms):
            for name, fm, us, ratio, ratio_wall, chk, ok, ok_floor in evaluator_levers(
                study.replace(formulation=form), x, args.rounds
            ):
                g = chk.get("grad", (float("nan"), float("nan")))
                disc = sum(chk[k] for k in DISCRETE)
                verdict = "pass" if ok else ("within floor" if ok_floor else "FAIL")
                print(f"| {name} | {fm} | {us:.1f} | {ratio:.2f} | {ratio_wall:.2f} | "
                      f"{chk['frequencies_hz'][0]:.1e},"
                      f" {chk['mlrf_hz'][0]:.1e}, {g[0]:.1e}; {g[1]:.1e} | {disc} | "
                      f"{verdict} |", flush=True)  # fmt: skip
    if "batch" in only:
        print("\nbatch size of the BatchEvaluator (gradients on, host post-processing included):")
        print("| batch | CPU us/sample | x batch 1024 |\n|---:|---:|---:|")
        for b, us, ratio in batch_size_rows(study, x, max(3, args.rounds // 3)):
            print(f"| {b} | {us:.1f} | {ratio:.2f} |", flush=True)
    if "devices" in only:
        env = dict(os.environ)
        env["XLA_FLAGS"] = env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, __file__, "--child-devices", "--n", str(args.n),
                              "--rounds", str(max(3, args.rounds // 2))], env=env, check=True,
                             capture_output=True, text=True, timeout=900)  # fmt: skip
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(
            f"\ntwo XLA host devices in one process (child, {time.perf_counter() - t0:.0f} s): "
            f"one device {r['single_us']:.1f} us/sample, shard_map over 2 "
            f"{r['sharded_us']:.1f} us/sample (x{r['single_us'] / r['sharded_us']:.2f}); "
            f"outputs bit-identical: {r['bit_identical']}; cores {r['cores_during']:.2f}"
        )


if __name__ == "__main__":
    main()
