"""Calibrate the flexible frame's EI to the paper's measured 4.45 Hz; regenerate this folder's
calibration results. Run from the repository root (relative paths only):

    nice -n 10 python experiments/flexframe/calibrate.py

1. ``jaxvib update`` on the registered model (n = 4): the EI that puts the ``frame-bending``
   family (its mode at the nominal design, followed by MAC) at 4.45 Hz, with its standard
   error from the assumed 1 % measurement error (update/).
2. The same EI at n = 4, 8, 16, 32 elements (mesh dependence), by Newton's method in ln EI on
   the exact derivative of the ``frame-bending`` rule's frequency.
3. Its uncertainty from the other parameters' ranges (RANGES below): the EI that meets 4.45 Hz
   in each of N_SAMPLES designs drawn uniformly from them (one vmapped Newton solve), and the
   first-order share of each parameter in Var(ln EI) from the implicit-function elasticities.
4. The mode-shape figure (mode_shape.png) and calibration.json, which NOTES.md quotes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxvib
from jaxvib.core.mlrf import parse_rule
from jaxvib.core.selection import solve_and_select
from jaxvib.models import HOWITZER
from jaxvib.models.flexframe import Layout, flexframe_model, interpolation, nodes

HERE = Path(os.path.relpath(Path(__file__).parent))  # relative: the outputs name their files
TARGET_HZ = 4.45  # the paper's modal test: lowest longitudinal bending resonance
N_SAMPLES = 256
MESHES = (4, 8, 16, 32)
# the other parameters' ranges, relative (uniform x0 (1 +- r)); the printed stiffnesses carry
# the paper's own contradictions (Table III swaps K_t and K_S), masses are weighed, the frame's
# rails, length and ends are jaxvib's assumptions
RANGES = {
    "K_t": 0.2, "K_SF": 0.2, "K_SM": 0.2, "K_SB": 0.2, "K_dv": 0.2, "K_fp": 0.2, "K_rp": 0.2,
    "m_Tg": 0.05, "I_ZTg": 0.2, "m_dv": 0.1, "m_fp": 0.1, "m_rp": 0.1, "mu_Tg": 0.2,
    "zeta_Tfront": 0.03, "zeta_Trear": 0.05,
}  # fmt: skip
# a plausible truck frame: two steel C-section rails (web h, flange b, thickness t, metres)
RAIL = {"h": 0.300, "b": 0.080, "t": 0.008, "E": 210e9}


def rail_ei(h, b, t, E):
    """EI (N m^2) of two C-section rails bending about their horizontal axis."""
    one = (b * h**3 - (b - t) * (h - 2 * t) ** 3) / 12
    return 2 * E * one


def run_update_cli() -> dict:
    out = HERE / "update"
    cmd = ["jaxvib", "update", "--model", "flexframe", "-t", f"frame-bending={TARGET_HZ}",
           "--fit", "EI_Tg", "--out", str(out), "--json"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, check=True)
    (HERE / "update_run.txt").write_text(" ".join(cmd) + "\n" + done.stdout)
    return json.loads(done.stdout)


def newton_solver(model):
    """ln EI -> (Hz, dominance) of the frame-bending rule, and a vmapped Newton solve of
    f(ln EI) = TARGET_HZ in ln f (f ~ EI^(1/2) for a bending mode: nearly linear in logs)."""
    rule = parse_rule("frame-bending", model)

    def bending(log_ei, p):
        q = dict(p, EI_Tg=jnp.exp(log_ei))
        _, _, modes, sel = solve_and_select(model, q, rule, formulation="absolute", shares=False)
        return modes.frequencies_hz[sel.index], sel.dominance

    def step(log_ei, p):
        f, slope = jax.jvp(lambda x: jnp.log(bending(x, p)[0]), (log_ei,), (1.0,))
        return log_ei - (f - jnp.log(TARGET_HZ)) / slope

    step = jax.jit(jax.vmap(step))
    check = jax.jit(jax.vmap(bending))

    def solve(p, log_ei):
        for _ in range(12):
            log_ei = step(log_ei, p)
        f, dominance = check(log_ei, p)
        return np.exp(np.asarray(log_ei)), np.asarray(f), np.asarray(dominance)

    return bending, solve


def batch(nominal: dict, size: int) -> dict:
    return {k: jnp.full(size, float(v)) for k, v in nominal.items()}


def mesh_study(nominal: dict) -> list[dict]:
    rows = []
    for n in MESHES:
        model = flexframe_model(n)
        _, solve = newton_solver(model)
        ei, f, dominance = solve(batch(nominal, 1), jnp.full(1, np.log(nominal["EI_Tg"])))
        rows.append({"n": n, "dof": model.n_dof, "EI": float(ei[0]), "hz": float(f[0]),
                     "dominance": float(dominance[0])})  # fmt: skip
        print(f"n = {n:2d} ({model.n_dof} DOF): EI = {ei[0]:.5g} N m^2", flush=True)
    return rows


def uncertainty(model, nominal: dict, ei_cal: float) -> dict:
    bending, solve = newton_solver(model)
    rng = np.random.default_rng(2016)
    p = batch(nominal, N_SAMPLES)
    for name, r in RANGES.items():
        p[name] = jnp.asarray(nominal[name] * (1 + r * rng.uniform(-1, 1, N_SAMPLES)))
    ei, f, dominance = solve(p, jnp.full(N_SAMPLES, np.log(ei_cal)))
    met = np.abs(f / TARGET_HZ - 1) < 1e-9
    # implicit function: d ln EI / d ln x = -(d ln f / d ln x) / (d ln f / d ln EI)
    at = {k: jnp.asarray(float(v)) for k, v in dict(nominal, EI_Tg=ei_cal).items()}
    grad = jax.jit(jax.grad(lambda q: jnp.log(bending(jnp.log(q["EI_Tg"]), q)[0])))(at)
    el = {k: float(grad[k]) * float(at[k]) for k in RANGES}
    e_ei = float(grad["EI_Tg"]) * ei_cal
    elastic = {k: -v / e_ei for k, v in el.items()}
    var = {k: elastic[k] ** 2 * RANGES[k] ** 2 / 3 for k in RANGES}  # uniform: r^2 / 3
    total = sum(var.values())
    ln_ei = np.log(ei[met])
    return {
        "n_samples": N_SAMPLES, "n_met": int(met.sum()),
        "ei_median": float(np.median(ei[met])),
        "ei_p05": float(np.quantile(ei[met], 0.05)), "ei_p95": float(np.quantile(ei[met], 0.95)),
        "sd_ln_ei": float(np.std(ln_ei, ddof=1)), "sd_ln_ei_linear": float(np.sqrt(total)),
        "min_dominance": float(dominance[met].min()),
        "elasticity_f_ei": e_ei,
        "share_of_var_ln_ei": {k: v / total for k, v in sorted(var.items(), key=lambda kv: -kv[1])},
        "elasticity_ei_cal": elastic,
    }  # fmt: skip


def frame_line(model, p, shape):
    """(x, w): the frame's absolute deflection along it for one mode (M-normalised shape)."""
    lay = Layout((model.n_dof - 23) // 2)
    xs = nodes(lay, p)
    x = jnp.linspace(xs[0], xs[-1], 400)
    value, _ = interpolation(x, xs)
    col = {d: i for i, d in enumerate(model.dof_names)}
    nodal = np.zeros(2 * lay.n + 2)
    nodal[list(lay.kept)] = np.asarray(shape)[lay.elastic]
    rigid = shape[col["y_Tg"]] + np.asarray(x) * shape[col["ph_Tg"]]
    return np.asarray(x), rigid + np.asarray(value) @ nodal


def figure(model, nominal, ei_cal, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = {k: jnp.asarray(float(v)) for k, v in dict(nominal, EI_Tg=ei_cal).items()}
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for rule, style in (("frame-bending", "-"), ("longitudinal", "--")):
        r = jaxvib.analyse(model, {k: float(v) for k, v in p.items()}, rule=rule)
        x, w = frame_line(model, p, np.asarray(r.shapes)[:, r.mlrf_mode])
        w = w / np.max(np.abs(w))
        ax.plot(x, w, style, label=f"{rule}: {r.mlrf_hz:.3f} Hz ({r.mlrf_label})")
    for name, sign, mark in (("zeta_tF", 1, "^"), ("zeta_tM", 1, "^"), ("zeta_tB", -1, "^"),
                             ("zeta_dvF", 1, "s"), ("zeta_dvB", 1, "s"), ("zeta_fpF", 1, "D"),
                             ("zeta_fpB", 1, "D"), ("zeta_rpF", -1, "v"), ("zeta_rpB", -1, "v")):
        ax.plot(sign * nominal[name], -1.15, mark, color="grey")  # fmt: skip
    ax.axhline(0, color="black", lw=0.5)
    ax.set_xlabel("station ahead of Tg's centre of gravity, m (axles ^, cab s, depots D v)")
    ax.set_ylabel("frame deflection (normalised)")
    ax.set_title(f"flexframe (n = {(model.n_dof - 23) // 2}), EI = {ei_cal:.3g} N m^2")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> int:
    jaxvib.configure()
    cli = run_update_cli()
    model = flexframe_model()
    nominal = dict(model.reference_parameters().values)
    ei_cli = float(cli["parameters"][0]["estimate"])
    print(f"jaxvib update: EI = {ei_cli:.5g} N m^2", flush=True)
    meshes = mesh_study(nominal)
    spread = uncertainty(model, nominal, ei_cli)
    print(json.dumps(spread, indent=1), flush=True)
    ei_rail = rail_ei(**RAIL)
    figure(flexframe_model(16), nominal, meshes[2]["EI"], HERE / "mode_shape.png")
    rigid = jaxvib.analyse(HOWITZER, HOWITZER.reference_parameters().values)
    result = {
        "target_hz": TARGET_HZ, "update_cli": cli, "meshes": meshes, "spread": spread,
        "rail_section": RAIL, "rail_ei": ei_rail, "ratio_cal_to_rail": ei_cli / ei_rail,
        "rigid_mlrf_hz": float(rigid.mlrf_hz), "ranges": RANGES,
    }  # fmt: skip
    (HERE / "calibration.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    print(f"rails EI {ei_rail:.4g} N m^2; calibrated / rails = {ei_cli / ei_rail:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
