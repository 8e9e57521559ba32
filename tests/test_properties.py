"""Property tests (hypothesis): the sound-curve fit, the config loader, the exact E-step."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, assume, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from robust_irl_cli.errors import ConfigError  # noqa: E402
from robust_irl_cli.sensors import sound, sound_fit  # noqa: E402
from robust_irl_cli.settings import Config, config_from_mapping, load_config  # noqa: E402
from robust_irl_cli.settings.schema import escape_key  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from brute_force import random_mdp, random_policy  # noqa: E402

REASONS = {sound.REASON_TOO_FEW, sound.REASON_DEGENERATE, sound.REASON_NON_FINITE,
           sound.REASON_NO_SIGNAL, sound.REASON_BELOW_NOISE, sound.REASON_BAD_K,
           sound.REASON_NO_CONVERGENCE}
FAST = settings(max_examples=int(os.environ.get("RIRL_PROPERTY_EXAMPLES", "150")), deadline=None,
                derandomize=not os.environ.get("RIRL_PROPERTY_EXAMPLES"),
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
wide = st.floats(min_value=-1e30, max_value=1e30, allow_nan=False, allow_infinity=False)


# -- the sound-curve fit ----------------------------------------------------------------------


def _check_fit(fit):
    assert isinstance(fit, sound.SoundFit)
    if fit.ok:
        assert fit.reason == ""
        assert np.all(np.isfinite(fit.params)) and math.isfinite(fit.rmse) and fit.rmse >= 0
        assert fit.cov.shape == (3, 3)
    else:
        assert fit.reason in REASONS, fit.reason
        assert np.all(np.isnan(fit.params))


@FAST
@given(st.lists(st.tuples(finite, finite), min_size=0, max_size=40),
       st.floats(min_value=1e-30, max_value=1e30), st.integers(0, 12))
def test_any_finite_samples_give_a_fit_or_a_documented_refusal(samples, k, min_samples):
    tau = np.array([s[0] for s in samples], dtype=float)
    y = np.array([s[1] for s in samples], dtype=float)
    _check_fit(sound_fit.fit_sound_curve(tau, y, k, min_samples=min_samples))


@FAST
@given(st.lists(st.floats(min_value=0, max_value=1), min_size=8, max_size=40, unique=True),
       st.floats(min_value=1e-30, max_value=1e30), st.floats(min_value=1e-30, max_value=1e30),
       st.lists(st.floats(min_value=-1, max_value=1), min_size=1, max_size=1))
def test_extreme_intensities_give_a_fit_or_a_refusal(tau, level, k, noise):
    """Intensities from 1e-30 to 1e30 (and any loudness in that range)."""
    t = np.array(sorted(tau))
    y = level / (1.0 + (t - 0.5) ** 2) * (1 + 0.01 * noise[0] * np.cos(40 * t))
    fit = sound_fit.fit_sound_curve(t, y, k)
    _check_fit(fit)
    assert fit.ok, fit.reason  # a clean positive curve at any scale is fitted


def _motion(draw):
    p0 = np.array([draw(st.floats(-4, 4)), draw(st.floats(-4, 4))])
    step = np.array([draw(st.floats(-1.5, 1.5)), draw(st.floats(-1.5, 1.5))])
    q = np.array([draw(st.floats(-4, 4)), draw(st.floats(-4, 4))])
    assume(np.min(np.linalg.norm(p0 + np.linspace(0, 1, 50)[:, None] * step - q, axis=1)) > 0.3)
    return sound.motion_curve(p0, p0 + step, q)


@st.composite
def noisy_epochs(draw):
    params = _motion(draw)
    n = draw(st.integers(10, 40))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    tau = np.sort(rng.random(n))
    y = sound.curve_intensity(tau, params, 1.0)
    y = y * (1 + 0.02 * rng.standard_normal(n))
    return tau, y


def _shifted(p, delta):
    """The coefficients of ``r^2(tau - delta)`` (the curve moved later by delta)."""
    a, b, c = p
    return np.array([a, b - 2 * a * delta, c - b * delta + a * delta * delta])


def _interval(tau):
    return min(0.0, float(np.min(tau))), max(1.0, float(np.max(tau)))


@FAST
@given(noisy_epochs(), st.floats(min_value=-3, max_value=3))
def test_a_time_shift_shifts_the_fitted_curve(epoch, delta):
    """Fitting the samples at tau + delta gives the same curve moved by delta, whenever each
    fit, moved, is also admissible for the other problem (the fit keeps its curve free of
    poles over [min(0, tau), max(1, tau)], an interval that does not move with the samples)."""
    tau, y = epoch
    a = sound_fit.fit_sound_curve(tau, y, 1.0)
    b = sound_fit.fit_sound_curve(tau + delta, y, 1.0)
    assert a.ok and b.ok, (a.reason, b.reason)  # clean motion curves are always fitted
    assume(sound_fit._min_on_interval(_shifted(a.params, delta), *_interval(tau + delta)) > 0)
    assume(sound_fit._min_on_interval(_shifted(b.params, -delta), *_interval(tau)) > 0)
    assert b.rmse == pytest.approx(a.rmse, rel=1e-5)
    np.testing.assert_allclose(sound.curve_intensity(tau + delta, b.params, 1.0),
                               sound.curve_intensity(tau, a.params, 1.0), rtol=1e-4)


@FAST
@given(noisy_epochs(), st.sampled_from([1e-30, 1e-10, 1e-3, 1e3, 1e10, 1e30]))
def test_scaling_intensity_and_loudness_together_changes_nothing(epoch, s):
    tau, y = epoch
    a = sound_fit.fit_sound_curve(tau, y, 1.0)
    b = sound_fit.fit_sound_curve(tau, y * s, s)
    assert a.ok == b.ok
    if a.ok:
        np.testing.assert_allclose(b.params, a.params, rtol=1e-6,
                                   atol=1e-6 * np.max(np.abs(a.params)))


@FAST
@given(noisy_epochs(), st.randoms(use_true_random=False))
def test_the_fit_does_not_depend_on_sample_order(epoch, rnd):
    tau, y = epoch
    order = list(range(tau.size))
    rnd.shuffle(order)
    a = sound_fit.fit_sound_curve(tau, y, 1.0)
    b = sound_fit.fit_sound_curve(tau[order], y[order], 1.0)
    assert a.ok == b.ok
    if a.ok:
        assert np.array_equal(a.params, b.params)


# -- the config loader ------------------------------------------------------------------------

def _schema_keys() -> dict[str, list[str]]:
    import dataclasses
    import typing

    hints = typing.get_type_hints(Config)
    out = {}
    for f in dataclasses.fields(Config):
        cls = hints[f.name]
        nested = dataclasses.is_dataclass(cls)
        out[f.name] = [g.name for g in dataclasses.fields(cls)] if nested else []
    return out


KEYS = _schema_keys()
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 6, 10 ** 6), finite,
                    st.text(max_size=12),
                    st.sampled_from(["corridor", "patrol", "auto", "1e400", "nan", "-inf"]))
values = st.recursive(scalars, lambda c: st.one_of(st.lists(c, max_size=3),
                                                    st.dictionaries(st.text(max_size=6), c,
                                                                    max_size=3)),
                      max_leaves=6)


@st.composite
def config_mappings(draw):
    data = {}
    for section in draw(st.lists(st.sampled_from(sorted(KEYS) + ["bogus"]), max_size=4,
                                 unique=True)):
        if draw(st.booleans()) and KEYS.get(section):
            keys = draw(st.lists(st.sampled_from(KEYS[section] + ["nope"]), max_size=4,
                                 unique=True))
            data[section] = {k: draw(values) for k in keys}
        else:
            data[section] = draw(values)
    if draw(st.booleans()):
        data.setdefault("domain", {})
        if isinstance(data["domain"], dict):
            data["domain"]["kind"] = draw(st.sampled_from(["corridor", "patrol"]))
    return data


def _load(tmp_path_factory, text: str):
    p = tmp_path_factory.mktemp("cfg") / "c.yaml"
    p.write_text(text, encoding="utf-8")
    return p, load_config(p)


# keys holding control characters: which examples hypothesis draws also depends on the
# constants of the modules imported so far (so on the collection order); these always run
CONTROL_KEYS = [
    {"a\nb": 1},
    {"domain": {"kind": "corridor", "sl\nip": 1}},
    {"domain": {"kind": "corridor", "\t": 1}},
    {"domain": {"kind": "patrol"}, "sound": {"x\ny": 0.1}},
    {"domain": {"kind": "corridor", "reward": {"a\nb": "x"}}},
    {"domain": {"kind": "corridor", "reward": {"a\tb": None}}},
    {"domain": {"kind": "corridor", "reward": {"\r": 1}}, "bogus\u2028": 1},
]


def _with_examples(test):
    for data in reversed(CONTROL_KEYS):
        test = example(data=data)(test)
    return test


@FAST
@given(data=config_mappings())
@_with_examples
def test_any_mapping_is_a_config_or_one_error_naming_the_key(tmp_path_factory, data):
    text = yaml.safe_dump(data, allow_unicode=True)
    try:
        _, cfg = _load(tmp_path_factory, text)
    except ConfigError as exc:
        msg = str(exc)
        assert msg.isprintable(), msg  # one line: no newline, tab or other control character
        body = msg.split(": ", 1)[1]
        named = body.split(":", 1)[0].strip()
        # the error names a dotted key path (e.g. domain.slip, sound, learn.methods[1]), a key
        # with control characters escaped ('a\nb')
        first = named.split(".")[0].split("[")[0]
        known = set(KEYS) | {escape_key(k) for k in data} | {"domain"}
        assert first in known or body.startswith("the top level"), msg
        return
    assert isinstance(cfg, Config)


def test_the_control_character_examples_are_errors_naming_the_escaped_key():
    for data in CONTROL_KEYS:
        with pytest.raises(ConfigError) as err:
            config_from_mapping(data)
        msg = str(err.value)
        assert msg.isprintable() and "'" in msg.split(":", 1)[0], msg


@FAST
@given(st.text(max_size=200))
def test_any_text_is_a_config_or_one_config_error(tmp_path_factory, text):
    try:
        _, cfg = _load(tmp_path_factory, text)
    except ConfigError as exc:
        assert "\n" not in str(exc)
        return
    assert isinstance(cfg, Config)


@pytest.mark.parametrize("tag", ["!!python/object/apply:os.system ['echo pwned']",
                                 "!!python/object:robust_irl_cli.settings.Config {}",
                                 "!!python/name:os.system", "!!binary aGVsbG8="])
def test_yaml_tags_that_construct_objects_are_refused(tmp_path, tag):
    p = tmp_path / "c.yaml"
    p.write_text(f"domain:\n  kind: corridor\n  name: {tag}\n")
    with pytest.raises(ConfigError) as err:
        load_config(p)
    assert "\n" not in str(err.value) and str(p) in str(err.value)


# -- the E-step -------------------------------------------------------------------------------


@st.composite
def estep_cases(draw):
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    s, a = draw(st.integers(1, 4)), draw(st.integers(1, 3))
    mdp = random_mdp(rng, s, a, deterministic=draw(st.booleans()))
    length = draw(st.integers(1, 6))
    stationary = draw(st.booleans())
    policy = random_policy(rng, s, a, None if stationary else length)
    scale = draw(st.sampled_from([1.0, 10.0, 1e3, 1e6, 1e12, 1e300]))
    le = rng.standard_normal((length, mdp.nnz)) * scale
    if draw(st.booleans()):  # some exact values drawn by hypothesis, extremes included
        flat = draw(st.lists(st.floats(min_value=-1e300, max_value=1e300), min_size=le.size,
                             max_size=le.size))
        le = np.array(flat).reshape(le.shape)
    return mdp, policy, le


@FAST
@given(estep_cases())
def test_smooth_marginals_are_distributions_for_any_finite_log_emissions(case):
    from robust_irl_cli.inference.smoothing import smooth

    mdp, policy, le = case
    post = smooth(mdp, policy, le)
    g = np.asarray(post.marginals)
    assert np.all(np.isfinite(g)) and np.all(g >= -1e-12)
    np.testing.assert_allclose(g.sum(axis=(-2, -1)), 1.0, atol=1e-9)
    assert math.isfinite(float(post.log_likelihood))
    tc = np.asarray(post.transition_counts)
    assert np.all(np.isfinite(tc)) and np.all(tc >= -1e-12)
    assert tc.sum() == pytest.approx(le.shape[0], rel=1e-9)


@FAST
@given(estep_cases(), st.floats(min_value=-1e6, max_value=1e6))
def test_a_constant_added_to_an_epochs_log_emissions_only_shifts_the_likelihood(case, c):
    from robust_irl_cli.inference.smoothing import smooth

    mdp, policy, le = case
    assume(np.max(np.abs(le)) < 1e6)
    a = smooth(mdp, policy, le)
    shifted = le.copy()
    shifted[0] += c
    b = smooth(mdp, policy, shifted)
    np.testing.assert_allclose(b.marginals, a.marginals, atol=1e-7)
    assert float(b.log_likelihood) == pytest.approx(float(a.log_likelihood) + c, rel=1e-9, abs=1e-6)
