"""Study files: the default study and its file, relative values, round trips, the content hash,
and a clear error (file + key + what is wrong) for every bad field."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from jaxvib.models import HOWITZER
from jaxvib.study import (
    Study,
    StudyError,
    VariedParameter,
    default_study,
    load_study,
    parse_study_text,
)

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ROOT / "experiments" / "studies"
NOMINAL = HOWITZER.reference_parameters().values


def test_the_documented_study_file_reads_with_the_defaults_it_states():
    """docs/studies.md is the file format's one description: its example is a valid study, and
    the defaults it shows are the reader's."""
    text = (ROOT / "docs" / "studies.md").read_text(encoding="utf-8")
    example = re.search(r"```toml\n(.*?)```", text, re.S).group(1)
    s = parse_study_text(example, source="docs/studies.md")
    bare = parse_study_text(
        '[vary.K_t]\ndistribution = "uniform"\nrange = "+-10 %"\n', source="bare"
    )
    for key in ("model", "formulation", "rule", "design", "n_samples", "seed", "chunk_size",
                "output_dir", "n_frequencies", "gradients"):  # fmt: skip
        assert getattr(s, key) == getattr(bare, key), key
    assert s.varied_names == ("K_S", "zeta_fp") and s.correlation[0, 1] == 0.3


def test_default_study_is_table_iii():
    s = default_study()
    assert s.varied_names == ("K_S", "K_t", "zeta_fp", "zeta_rp", "m_dv", "m_rp")
    ranges = {v.name: (v.args["low"], v.args["high"]) for v in s.varied}
    assert ranges == {
        "K_S": (5e3, 5e5), "K_t": (5e3, 5e5), "zeta_fp": (0.5, 4.0), "zeta_rp": (0.1, 3.0),
        "m_dv": (500.0, 1500.0), "m_rp": (500.0, 1550.0),
    }  # fmt: skip
    assert all(v.distribution == "uniform" for v in s.varied)
    inputs = s.inputs
    assert inputs["K_S"] == {"K_SM": 0.0, "K_SB": 0.0}
    assert inputs["zeta_fp"] == pytest.approx(
        {"zeta_fp": 0.0, "zeta_fpF": NOMINAL["zeta_fpF"] - NOMINAL["zeta_fp"], "zeta_fpB": 0.0}
    )
    assert inputs["zeta_rp"]["zeta_rpF"] == pytest.approx(1.23 - 1.515)
    assert (s.model, s.formulation, s.rule, s.design) == (
        "howitzer",
        HOWITZER.formulation,  # "absolute": argued in the README
        HOWITZER.default_preset,  # "longitudinal": argued in the README
        "sobol",
    )
    assert (s.n_samples, s.seed, s.chunk_size, s.n_frequencies, s.gradients, s.output_dir) == (
        16384, 2016, 4096, 6, True, "runs/default",
    )  # fmt: skip
    assert dict(s.parameters) == dict(NOMINAL)
    assert load_study(None) == s


def test_table3_file_equals_default_study():
    loaded = load_study(STUDIES / "table3_uniform.toml")
    assert loaded == default_study()
    assert loaded.content_hash() == default_study().content_hash()
    assert loaded.source.endswith("table3_uniform.toml")


@pytest.mark.parametrize("path", sorted(STUDIES.glob("*.toml")), ids=lambda p: p.name)
def test_every_example_study_loads_and_round_trips(path):
    s = load_study(path)
    again = parse_study_text(s.to_toml(), source="round-trip")
    assert again == s
    assert again.content_hash() == s.content_hash()
    assert again.to_toml() == s.to_toml()  # canonical: a fixed point


def test_tolerances_study_resolves_relative_values():
    s = load_study(STUDIES / "tolerances.toml")
    by = {v.name: v for v in s.varied}
    ks, kt = by["K_S"], by["K_t"]
    assert ks.distribution == kt.distribution == "truncnormal"
    assert ks.args == pytest.approx({"mean": 210e3, "sd": 10.5e3, "low": 178.5e3, "high": 241.5e3})
    assert kt.args == pytest.approx({"mean": 240e3, "sd": 12e3, "low": 204e3, "high": 276e3})
    assert by["m_dv"].args == pytest.approx({"median": 1308.0, "sigma": 0.05})
    assert by["m_rp"].args == pytest.approx({"median": 1443.0 * 1.02, "sigma": 0.08})
    assert by["K_SF"].args == pytest.approx({"low": 45e3, "mode": 50e3, "high": 52.5e3})
    assert by["zeta_fp"].args == pytest.approx({"low": 2.26 * 0.95, "high": 2.26 * 1.05})


HEAD = '[study]\ndesign = "mc"\nn_samples = 100\n'


def _one(entry: str, extra: str = "") -> Study:
    return parse_study_text(HEAD + extra + "[vary.K_t]\n" + entry, source="inline.toml")


def test_relative_spellings_agree():
    k0 = NOMINAL["K_t"]
    absolute = _one(f'distribution = "uniform"\nlow = {0.9 * k0!r}\nhigh = {1.1 * k0!r}\n')
    spellings = [
        'distribution = "uniform"\nrange = "+-10 %"\n',
        'distribution = "uniform"\nrange = "±10%"\n',
        'distribution = "uniform"\nrange = "+/- 10 %"\n',
        'distribution = "uniform"\nrelative = true\nlow = -0.1\nhigh = 0.1\n',
        'distribution = "uniform"\nlow = "-10 %"\nhigh = "+10 %"\n',
    ]
    for text in spellings:
        s = _one(text)
        assert s.varied[0].args == pytest.approx(absolute.varied[0].args, rel=1e-15), text


def test_fixed_changes_the_nominal_of_relative_values_and_shifts():
    text = """
[study]
n_samples = 64
[fixed]
K_t = 3.0e5
zeta_fpF = 3.5
[vary.K_t]
distribution = "lognormal"
sigma = 0.1
[vary.zeta_fp]
shift = ["zeta_fpF"]
distribution = "uniform"
range = "+-10 %"
"""
    s = parse_study_text(text, source="f.toml")
    assert s.parameters["K_t"] == 3.0e5 and s.parameters["zeta_fpF"] == 3.5
    assert s.varied[0].args["median"] == 3.0e5
    assert s.varied[1].targets["zeta_fpF"] == pytest.approx(3.5 - 2.26)
    assert parse_study_text(s.to_toml(), source="again") == s


def test_alias_with_offsets_round_trips():
    text = """
[study]
n_samples = 64
[vary.depot]
same = ["zeta_fpB"]
offsets = { zeta_fpF = 0.5 }
distribution = "triangular"
low = 1.0
mode = 2.0
high = 3.0
"""
    s = parse_study_text(text, source="a.toml")
    assert s.varied[0].targets == {"zeta_fpB": 0.0, "zeta_fpF": 0.5}
    again = parse_study_text(s.to_toml(), source="again")
    assert again == s and again.content_hash() == s.content_hash()


def test_content_hash_ignores_what_does_not_decide_rows():
    s = default_study()
    same = [
        s.replace(chunk_size=1000),
        s.replace(output_dir="elsewhere"),
        parse_study_text(s.to_toml(), source="/some/other/path.toml"),
    ]
    for other in same:
        assert other == s or other.chunk_size != s.chunk_size or other.output_dir != s.output_dir
        assert other.content_hash() == s.content_hash()


def test_content_hash_changes_with_every_row_deciding_field():
    s = default_study()
    first = s.varied[0]
    wider = VariedParameter(first.name, first.targets, "uniform", {"low": 5e3, "high": 6e5})
    untied = VariedParameter(first.name, {"K_SM": 0.0}, "uniform", dict(first.args))
    changed = {
        "seed": s.replace(seed=1),
        "n_samples (lhs)": s.replace(design="lhs", n_samples=1000),
        "design": s.replace(design="lhs"),
        "formulation": s.replace(
            formulation=next(f for f in ("paper", "absolute") if f != s.formulation)
        ),
        "rule": s.replace(rule="lowest"),
        "n_frequencies": s.replace(n_frequencies=3),
        "gradients": s.replace(gradients=False),
        "parameters": s.replace(parameters={**s.parameters, "K_SF": 6e4}),
        "args": s.replace(varied=(wider, *s.varied[1:])),
        "targets": s.replace(varied=(untied, *s.varied[1:])),
        "order": s.replace(varied=(s.varied[1], s.varied[0], *s.varied[2:])),
    }
    hashes = {k: v.content_hash() for k, v in changed.items()}
    assert s.content_hash() not in hashes.values()
    assert len(set(hashes.values())) == len(hashes)


@pytest.mark.slow  # a fresh interpreter imports jax (~5 s)
def test_content_hash_is_stable_across_processes():
    code = (
        "from jaxvib.study import load_study;"
        f"print(load_study({str(STUDIES / 'tolerances.toml')!r}).content_hash())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    ).stdout.strip()
    assert out == load_study(STUDIES / "tolerances.toml").content_hash()
    assert len(out) == 64 and int(out, 16) >= 0


def test_replace_revalidates():
    with pytest.raises(StudyError, match="n_samples"):
        default_study().replace(n_samples=0)
    with pytest.raises(StudyError, match="design"):
        default_study().replace(design="halton")


def test_file_level_errors(tmp_path):
    with pytest.raises(StudyError, match="not found"):
        load_study(tmp_path / "missing.toml")
    bad = tmp_path / "broken.toml"
    bad.write_text("[study\n")
    with pytest.raises(StudyError, match=r"broken\.toml: not valid TOML"):
        load_study(bad)


BASE = """[study]
model = "howitzer"
formulation = "paper"
rule = "lowest"
design = "lhs"
n_samples = 100
seed = 1
chunk_size = 10
output_dir = "runs/x"
[outputs]
n_frequencies = 6
gradients = true
"""
K_T = '[vary.K_t]\ndistribution = "uniform"\nlow = 1e5\nhigh = 3e5\n'

# (id, file text, the key the message must name, what it must say)
BAD = [
    ("unknown-table", BASE + "[varry.K_t]\n" + K_T, "varry", "did you mean vary"),
    ("unknown-study-key", BASE.replace("seed", "sead") + K_T, "[study]", "did you mean seed"),
    ("unknown-output-key", BASE + "n_freq = 3\n" + K_T, "[outputs]", "n_freq"),
    ("unknown-model", BASE.replace('"howitzer"', '"howitser"') + K_T, "[study]", "howitser"),
    ("unknown-formulation", BASE.replace('"paper"', '"papr"') + K_T, "[study]", "formulation"),
    ("unknown-design", BASE.replace('"lhs"', '"halton"') + K_T, "[study]", "design must be"),
    ("bad-rule", BASE.replace('"lowest"', '"share:Tgx>=0.5"') + K_T, "[study]", "unknown target"),
    ("bad-rule-threshold", BASE.replace('"lowest"', '"share:Tg>=2"') + K_T, "[study]", "(0, 1]"),
    ("n-samples-zero", BASE.replace("n_samples = 100", "n_samples = 0") + K_T, "[study]",
     "n_samples must be >= 1"),
    ("n-samples-float", BASE.replace("n_samples = 100", "n_samples = 10.5") + K_T, "[study]",
     "n_samples must be an integer"),
    ("chunk-negative", BASE.replace("chunk_size = 10", "chunk_size = -1") + K_T, "[study]",
     "chunk_size must be >= 1"),
    ("seed-negative", BASE.replace("seed = 1", "seed = -3") + K_T, "[study]", "seed must be"),
    ("chunk-too-big", BASE.replace("chunk_size = 10", "chunk_size = 1073741824") + K_T,
     "[study]", "chunk_size must be <= 65536"),
    ("n-frequencies", BASE.replace("n_frequencies = 6", "n_frequencies = 30") + K_T, "[outputs]",
     "1..23"),
    ("gradients-not-bool", BASE.replace("gradients = true", 'gradients = "yes"') + K_T,
     "[outputs]", "true or false"),
    ("no-vary", BASE, "[vary", "at least one input"),
    ("unknown-parameter", BASE + '[vary.K_tt]\ndistribution = "uniform"\nlow = 1\nhigh = 2\n',
     "[vary.K_tt]", "did you mean K_t"),
    ("unknown-vary-key", BASE + K_T + "hihg = 4e5\n", "[vary.K_t]", "did you mean high"),
    ("unknown-distribution", BASE + '[vary.K_t]\ndistribution = "gauss"\nlow = 1\nhigh = 2\n',
     "[vary.K_t]", "distribution must be one of"),
    ("missing-distribution", BASE + "[vary.K_t]\nlow = 1\nhigh = 2\n", "[vary.K_t]",
     "distribution is missing"),
    ("missing-arg", BASE + '[vary.K_t]\ndistribution = "uniform"\nlow = 1\n', "[vary.K_t]",
     "high is missing"),
    ("wrong-arg", BASE + '[vary.K_t]\ndistribution = "uniform"\nlow = 1\nhigh = 2\nsd = 1\n',
     "[vary.K_t]", "not a parameter of uniform"),
    ("low-ge-high", BASE + '[vary.K_t]\ndistribution = "uniform"\nlow = 3e5\nhigh = 1e5\n',
     "[vary.K_t]", "low must be < high"),
    ("low-eq-high", BASE + '[vary.K_t]\ndistribution = "uniform"\nlow = 3e5\nhigh = 3e5\n',
     "[vary.K_t]", "low must be < high"),
    ("sd-zero", BASE + '[vary.K_t]\ndistribution = "truncnormal"\nmean = 2e5\nsd = 0\n'
     "low = 1e5\nhigh = 3e5\n", "[vary.K_t]", "sd must be > 0"),
    ("sd-negative-relative", BASE + '[vary.K_t]\ndistribution = "truncnormal"\nsd = "-5 %"\n'
     'range = "+-10 %"\n', "[vary.K_t]", "sd must be > 0"),
    ("sigma-zero", BASE + '[vary.K_t]\ndistribution = "lognormal"\nsigma = 0.0\n', "[vary.K_t]",
     "sigma must be > 0"),
    ("sigma-percent", BASE + '[vary.K_t]\ndistribution = "lognormal"\nsigma = "5 %"\n',
     "[vary.K_t]", "sigma must be a plain number"),
    ("median-negative", BASE + '[vary.K_t]\ndistribution = "lognormal"\nmedian = -1.0\n'
     "sigma = 0.1\n", "[vary.K_t]", "median of a lognormal must be > 0"),
    ("mode-outside", BASE + '[vary.K_t]\ndistribution = "triangular"\nlow = 1e5\nmode = 4e5\n'
     "high = 3e5\n", "[vary.K_t]", "mode must lie in [low, high]"),
    ("normal-on-stiffness", BASE + '[vary.K_t]\ndistribution = "normal"\nmean = 2e5\nsd = 1e4\n',
     "[vary.K_t]", "use truncnormal (with low) or lognormal"),
    ("normal-on-mass-relative", BASE + '[vary.m_dv]\ndistribution = "normal"\nsd = "1 %"\n',
     "[vary.m_dv]", "m_dv is a mass"),
    ("normal-on-length", BASE + '[vary.zeta_fp]\ndistribution = "normal"\nsd = 0.1\n',
     "[vary.zeta_fp]", "zeta_fp is a distance"),
    ("uniform-negative-stiffness", BASE + '[vary.K_t]\ndistribution = "uniform"\nlow = -1e4\n'
     "high = 3e5\n", "[vary.K_t]", "K_t is a stiffness and must be > 0"),
    ("zero-mass", BASE + '[vary.m_dv]\ndistribution = "uniform"\nlow = 0.0\nhigh = 300\n',
     "[vary.m_dv]", "must be > 0"),
    ("relative-below-zero", BASE + '[vary.m_dv]\ndistribution = "uniform"\nrange = "+-120 %"\n',
     "[vary.m_dv]", "must be > 0"),
    ("truncnormal-below-zero", BASE + '[vary.K_t]\ndistribution = "truncnormal"\nmean = 1e5\n'
     "sd = 5e4\nlow = -1e4\nhigh = 3e5\n", "[vary.K_t]", "must be > 0"),
    ("negative-length", BASE + '[vary.zeta_fp]\ndistribution = "uniform"\nlow = -0.5\nhigh = 1\n',
     "[vary.zeta_fp]", "must be >= 0"),
    ("shifted-mass-negative", BASE + '[vary.m_dv]\noffsets = { m_rp = -1000.0 }\n'
     'distribution = "uniform"\nlow = 500\nhigh = 900\n', "[vary.m_dv]", "m_rp is a mass"),
    ("truncnormal-empty", BASE + '[vary.K_t]\ndistribution = "truncnormal"\nmean = 0.0\nsd = 1.0\n'
     "low = 1e5\nhigh = 3e5\n", "[vary.K_t]", "of the normal's probability"),
    ("tied-target-missing", BASE + '[vary.K_S]\nsame = ["K_SM", "K_SX"]\n'
     'distribution = "uniform"\nlow = 1e5\nhigh = 3e5\n', "[vary.K_S]", "no parameter 'K_SX'"),
    ("shift-target-missing", BASE + '[vary.zeta_fp]\nshift = ["zeta_fpf"]\n'
     'distribution = "uniform"\nlow = 1\nhigh = 2\n', "[vary.zeta_fp]", "did you mean zeta_fpF"),
    ("tied-twice", BASE + K_T + '[vary.K_S]\nsame = ["K_t"]\ndistribution = "uniform"\n'
     "low = 1e5\nhigh = 3e5\n", "[vary.K_S]", "already set by [vary.K_t]"),
    ("tied-units-differ", BASE + '[vary.K_S]\nsame = ["K_SM", "m_dv"]\n'
     'distribution = "uniform"\nlow = 1e3\nhigh = 3e3\n', "[vary.K_S]", "share one unit"),
    ("alias-nominals-differ", BASE + '[vary.K_X]\nsame = ["K_SF", "K_SM"]\n'
     'distribution = "uniform"\nrange = "+-10 %"\n', "[vary.K_X]", "has none"),
    ("same-not-list", BASE + '[vary.K_S]\nsame = "K_SM"\ndistribution = "uniform"\n'
     "low = 1e5\nhigh = 3e5\n", "[vary.K_S]", "same must be a list"),
    ("bad-percent", BASE + '[vary.K_t]\ndistribution = "uniform"\nlow = "ten %"\nhigh = 1e6\n',
     "[vary.K_t]", 'like "-10 %"'),
    ("bad-range", BASE + '[vary.K_t]\ndistribution = "uniform"\nrange = "10 %"\n', "[vary.K_t]",
     'range must look like "+-10 %"'),
    ("range-and-low", BASE + '[vary.K_t]\ndistribution = "uniform"\nrange = "+-1 %"\nlow = 1.0\n',
     "[vary.K_t]", "either range or low/high"),
    ("relative-not-bool", BASE + K_T + 'relative = "yes"\n', "[vary.K_t]", "relative must be"),
    ("arg-not-number", BASE + '[vary.K_t]\ndistribution = "uniform"\nlow = true\nhigh = 2e5\n',
     "[vary.K_t]", "low must be a number"),
    ("arg-infinite", BASE + '[vary.K_t]\ndistribution = "uniform"\nlow = 1e5\nhigh = inf\n',
     "[vary.K_t]", "high must be finite"),
    ("fixed-unknown", BASE + "[fixed]\nK_SG = 1.0\n" + K_T, "[fixed.K_SG]", "did you mean"),
    ("fixed-negative-mass", BASE + "[fixed]\nm_Tg = -4.0\n" + K_T, "[fixed.m_Tg]",
     "must be > 0"),
    ("fixed-not-number", BASE + '[fixed]\nm_Tg = "heavy"\n' + K_T, "[fixed.m_Tg]",
     "must be a number"),
    ("fixed-tiny-mass", BASE + "[fixed]\nm_Tg = 1e-300\n" + K_T, "[fixed.m_Tg]",
     "m_Tg is a mass and must lie in [0.001, 1e+09] kg; got 1e-300"),
    ("fixed-huge-mass", BASE + "[fixed]\nm_Tg = 1e300\n" + K_T, "[fixed.m_Tg]",
     "must lie in [0.001, 1e+09] kg"),
    ("varied-tiny-mass", BASE + '[vary.m_dv]\ndistribution = "uniform"\nlow = 1e-300\n'
     "high = 1000\n", "[vary.m_dv]", "must lie in [0.001, 1e+09] kg; low gives 1e-300"),
    ("varied-huge-mass", BASE + '[vary.m_dv]\ndistribution = "uniform"\nlow = 500\n'
     "high = 1e300\n", "[vary.m_dv]", "high gives 1e+300"),
    ("lognormal-huge-median", BASE + '[vary.m_dv]\ndistribution = "lognormal"\n'
     "median = 1e300\nsigma = 0.1\n", "[vary.m_dv]", "1e-09 quantile gives 5.489"),
    ("huge-stiffness", BASE + '[vary.K_t]\ndistribution = "uniform"\nlow = 1e5\n'
     "high = 1e300\n", "[vary.K_t]", "K_t is a stiffness and must lie in"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "key", "what"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_every_bad_field_gives_a_clear_error(tmp_path, text, key, what):
    path = tmp_path / "bad_study.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(StudyError) as info:
        load_study(path)
    message = str(info.value)
    assert message.startswith(f"{path}:"), message
    assert key in message, message
    assert what in message, message


def test_the_base_of_the_bad_cases_is_valid():
    s = parse_study_text(BASE + K_T, source="base.toml")
    assert s.varied_names == ("K_t",) and s.design == "lhs" and s.rule == "lowest"


def test_integral_float_sample_count_is_accepted():
    s = parse_study_text(BASE.replace("n_samples = 100", "n_samples = 1e6") + K_T, source="x")
    assert s.n_samples == 1_000_000 and isinstance(s.n_samples, int)


def test_lognormal_on_mass_is_allowed_and_mean_defaults_to_nominal():
    s = parse_study_text(
        BASE + '[vary.m_dv]\ndistribution = "lognormal"\nsigma = 0.1\n'
        '[vary.K_t]\ndistribution = "truncnormal"\nsd = "5 %"\nlow = 1e5\nhigh = 4e5\n',
        source="x",
    )
    assert s.varied[0].args["median"] == NOMINAL["m_dv"]
    assert s.varied[1].args["mean"] == NOMINAL["K_t"]
    assert s.varied[1].args["sd"] == pytest.approx(0.05 * NOMINAL["K_t"])
