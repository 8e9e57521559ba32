"""The ``learn`` stage: ingest artifacts in, one cached result per method out.

Input is an MCAP log (ingested on the way, through the cache) or an ingest artifact
directory (a cache entry or an ``rirl ingest --out`` copy). Per method the cache entry
holds ``result.json`` (method, settings, theta, metrics where the true reward is known,
the EM log-likelihood trace, iterations, seconds, the bootstrap's ``intervals``) and
``policy.npz`` (the learned greedy policy for the evaluation discount, the soft
finite-horizon policy, the bootstrap's refitted weights).

Windows: learning uses the ingest's windows of exactly ``ingest.window`` epochs; a
shorter last window is skipped and counted in ``result.json`` (``epochs_skipped``).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..core.parallel import resolve_jobs
from ..core.planning import soft_backup, value_iteration
from ..domains import Domain, build_domain
from ..errors import UserError
from ..inference.motion_form import MotionLogEmissions
from ..irl.bootstrap import BootstrapResult
from ..irl.methods import (
    MethodOutcome,
    run_method,
    scores,
)
from ..irl.options import FitOptions
from ..sensors.observation import (
    Motions,
    in_view_fraction,
    range_motion_emissions,
    sound_params_motion_emissions,
    sound_samples_motion_emissions,
    support_motions,
)
from ..settings import Config
from ..settings.schema import to_mapping
from .cache import Cache, stage_key
from .calibration import (
    Calibration,
    calibrate,
    calibrated_emissions,
    calibrated_outcome,
    calibrates,
    configured_gains,
    gains_record,
    sound_model,
)
from .ingest import IngestResult, ingest_logs, load_ingest
from .source import code_version
from .uncertainty import (
    PosteriorMean,
    bootstrap_run,
    credible_record,
    identification_record,
    intervals_record,
    posterior_mean,
)

STAGE = "learn"
RESULT_KIND = "learn_result"  # result.json's "kind": what the report reads as a learn result


class LearningData(NamedTuple):
    """What learning needs from an ingest entry.

    Attributes:
        log_emissions: ``(W, L, nnz)`` per full window, kept per distinct motion
            (``MotionLogEmissions``; ``np.asarray`` gives the support-form array).
        truth: ``(states (W, L+1), actions (W, L))`` or ``None`` without ground truth.
        theta_true: the true reward ``(K,)`` if the log carries one, else ``None``.
        info: counts for the result (windows, epochs used and skipped, noise estimate).
    """

    log_emissions: np.ndarray
    truth: tuple[np.ndarray, np.ndarray] | None
    theta_true: np.ndarray | None
    info: dict


def resolve_input(path, cfg: Config, cache: Cache, force: bool = False,
                  say: Callable[[str], None] = lambda m: None) -> tuple[IngestResult, str]:
    """Load (ingesting first if ``path`` is a log, or a list of logs) and return the entry with
    its input key."""
    if isinstance(path, (list, tuple)):
        entry = ingest_logs([Path(p) for p in path], cfg, cache, force=force, progress=say)
        return load_ingest(entry), json.loads((entry / "manifest.json").read_text())["key"]
    p = Path(path)
    if p.is_dir():
        ing = load_ingest(p)
        _check_same_domain(p, ing, cfg)
        manifest = p / "manifest.json"
        if manifest.is_file():
            key = json.loads(manifest.read_text()).get("key")
        else:
            key = None
        if not key:
            h = hashlib.sha256()
            for name in ("epochs.csv", "samples.npz", "meta.json"):
                h.update((p / name).read_bytes())
            key = h.hexdigest()
        return ing, key
    if p.suffix.lower() in (".json", ".csv"):
        raise UserError(f"{p}: expected a log (.mcap) or an ingest directory, "
                        "not a file of results")
    entry = ingest_logs([p], cfg, cache, force=force, progress=say)
    return load_ingest(entry), json.loads((entry / "manifest.json").read_text())["key"]


def _check_same_domain(path: Path, ing: IngestResult, cfg: Config) -> None:
    """Refuse an ingest entry made for another domain (kind or cell size): its epochs'
    sightings, view and states are the other grid's, and learning from them runs to a
    wrong answer without an error."""
    made = ing.meta.get("domain") or {}
    now = to_mapping(cfg.domain)
    for key in ("kind", "cell_size"):
        if key in made and made[key] != now.get(key):
            raise UserError(f"{path}: this ingest was made with domain.{key} {made[key]!r}, "
                            f"but the config says {now.get(key)!r}: ingest the log again with "
                            f"this config, or learn with --set domain.{key}={made[key]}")


def learning_data(domain: Domain, ing: IngestResult, cfg: Config, observation: str,
                  epochs: int | None = None, *,
                  log_emissions: np.ndarray | None = None) -> LearningData:
    """Emissions per full window, truth and true reward from an ingest entry.

    ``epochs``: learn from the log's first this many epochs only (the windows lying wholly
    inside them); ``None`` uses the whole log. ``log_emissions``: ``(W, L, nnz)`` made
    elsewhere for these windows (the calibrated sound's), else ``epoch_motion_log_emissions``'.
    """
    df = ing.epochs
    full, skipped, length = _full_windows(ing, cfg, epochs)
    rows = np.concatenate(full)
    sigma = float(ing.meta.get("pooled_noise_std", math.nan))
    w = len(full)
    if log_emissions is None:
        log_m, motions = epoch_motion_log_emissions(domain, ing, cfg, observation, rows)
        log_emissions = MotionLogEmissions(log_m.reshape(w, length, -1), motions.index)
    truth = None
    if ing.has_ground_truth and df["true_state"].notna().all():
        st = df["true_state"].to_numpy()
        nx = df["true_next_state"].to_numpy()
        ac = df["true_action"].to_numpy()
        states = np.stack([np.append(st[r], nx[r[-1]]) for r in full]).astype(np.int64)
        actions = np.stack([ac[r] for r in full]).astype(np.int64)
        truth = (states, actions)
    theta_true = _true_theta(domain, ing.meta)
    info = {"windows": w, "window_length": length, "epochs_used": len(rows),
            "epochs_skipped": skipped, "pooled_noise_std": sigma}
    if epochs is not None:
        info["epochs_limit"] = int(epochs)
    if log_emissions.shape != (w, length, domain.mdp.nnz):
        raise ValueError(f"log_emissions: expected {(w, length, domain.mdp.nnz)}, "
                         f"got {log_emissions.shape}")
    return LearningData(log_emissions, truth, theta_true, info)


def _full_windows(ing: IngestResult, cfg: Config, epochs: int | None
                  ) -> tuple[list[np.ndarray], int, int]:
    """The epochs-table rows of each window of exactly ``ingest.window`` epochs (within the
    first ``epochs`` if given), the count of epochs in shorter ones, and the length."""
    length = int(ing.meta.get("window", cfg.ingest.window))
    windows = ing.windows()
    if epochs is not None:
        windows = [w for w in windows if len(w[2]) and int(np.max(w[2])) < epochs]
    full = [rows for _, _, rows in windows if len(rows) == length]
    skipped = int(sum(len(rows) for _, _, rows in windows if len(rows) != length))
    if not full:
        limit = f" within its first {epochs}" if epochs is not None else ""
        raise UserError(
            f"{ing.path}: no complete window of {length} epochs{limit} "
            f"({len(ing.epochs)} epochs in all); ingest with a smaller ingest.window"
        )
    return full, skipped, length


def calibrated_learning_data(domain: Domain, ing: IngestResult, cfg: Config,
                             epochs: int | None = None) -> tuple[LearningData, Calibration]:
    """``learning_data`` at the gains and noise learned with the reward
    (``sound.calibrate``; ``stages.calibration``), and the calibration run. The emissions are
    the calibration's own at its final gains, so every method learns from those its
    last reward step fitted."""
    full, _, _ = _full_windows(ing, cfg, epochs)
    rows = np.concatenate(full)
    observation = cfg.learn.observation
    model = sound_model(domain, ing, cfg, observation, rows, len(full),
                        lambda motions: _range_motion_part(domain, ing, cfg, rows, motions))
    run = calibrate(domain, ing, cfg, model, fit_options(cfg))
    data = learning_data(domain, ing, cfg, observation, epochs,
                         log_emissions=calibrated_emissions(model, run.result))
    return data, run


def epoch_log_emissions(domain: Domain, ing: IngestResult, cfg: Config, observation: str,
                        rows: np.ndarray) -> np.ndarray:
    """``log e_i`` ``(len(rows), nnz)`` for the epochs table's ``rows`` (support form), from
    the sound (``samples`` or ``params`` likelihood), the range finder, or both (``fused``)."""
    log_m, motions = epoch_motion_log_emissions(domain, ing, cfg, observation, rows)
    return motions.scatter(log_m)


def epoch_motion_log_emissions(domain: Domain, ing: IngestResult, cfg: Config,
                               observation: str, rows: np.ndarray) -> tuple[np.ndarray, Motions]:
    """``epoch_log_emissions`` per distinct motion: ``((len(rows), M), motions)``, the sensors'
    terms summed motion by motion (the support form is ``motions.scatter`` of it)."""
    df = ing.epochs
    rows = np.asarray(rows, dtype=np.int64)
    motions = support_motions(domain)
    log_m = np.zeros((len(rows), len(motions.kind)))
    sigma = float(ing.meta.get("pooled_noise_std", math.nan))
    if observation in ("sound", "fused"):
        loud = tuple(float(k) for k in configured_gains(cfg))
        listener = np.asarray(ing.meta.get("listener", domain.geometry.listener), dtype=float)
        if cfg.sound.likelihood == "samples":
            if not math.isfinite(sigma) or sigma <= 0:
                raise UserError(f"{ing.path}: no sound noise estimate (no epoch could be fitted); "
                                "cannot use the samples likelihood")
            samples = [ing.sound(int(r)) for r in rows]
            log_m += sound_samples_motion_emissions(
                motions, listener, loud, [s[0] for s in samples], [s[1] for s in samples], sigma,
                resolve_jobs(cfg.learn.jobs))
        else:
            params = df[["a", "b", "c"]].to_numpy(dtype=float)[rows]
            cov = _covariances(df)[rows]
            k_ref = float(ing.meta.get("fit_loudness", cfg.sound.k_move))
            model_cov = np.eye(3) * cfg.sound.model_noise**2
            log_m += sound_params_motion_emissions(motions, listener, loud, k_ref, params, cov,
                                                   model_cov)
    if observation in ("range", "fused"):
        log_m += _range_motion_part(domain, ing, cfg, rows, motions)
    return log_m, motions


def _range_motion_part(domain: Domain, ing: IngestResult, cfg: Config, rows: np.ndarray,
                       motions) -> np.ndarray:
    """The range finder's log-emissions per distinct motion, ``(len(rows), M)``."""
    n, xy, tau = _sighting_summary(ing, rows)
    frames = cfg.range.rate_hz * float(ing.meta.get("epoch_seconds", 1.0))
    return range_motion_emissions(
        motions, in_view_fraction(motions, domain), n, xy, tau,
        noise_std=max(cfg.range.noise_std, 1e-3), detect_prob=cfg.range.detect_prob,
        frames_per_epoch=frames, unseen=cfg.range.unseen, **range_extent(domain, cfg),
    )


def range_extent(domain: Domain, cfg: Config) -> dict[str, float]:
    """The sighting likelihood's square, as ``range_motion_emissions`` keywords: the domain's
    cell (its side, the grid's yaw) for ``range.extent: cell``, nothing for ``point``."""
    if cfg.range.extent == "point":
        return {"cell_size": 0.0, "grid_yaw": 0.0}
    yaw = float(domain.grid.origin[2]) if domain.grid is not None else 0.0
    return {"cell_size": float(domain.cell_size), "grid_yaw": yaw}


def _covariances(df) -> np.ndarray:
    cols = ["cov_aa", "cov_ab", "cov_ac", "cov_bb", "cov_bc", "cov_cc"]
    v = df[cols].to_numpy(dtype=float)
    aa, ab, ac, bb, bc, cc = v.T
    return np.stack([np.stack([aa, ab, ac], -1), np.stack([ab, bb, bc], -1),
                     np.stack([ac, bc, cc], -1)], axis=-2)


def _sighting_summary(ing: IngestResult, rows: np.ndarray):
    n = np.zeros(len(rows), dtype=np.int64)
    xy = np.full((len(rows), 2), np.nan)
    tau = np.full(len(rows), np.nan)
    for k, r in enumerate(rows):
        t, p = ing.sightings(int(r))
        if len(t):
            n[k], xy[k], tau[k] = len(t), p.mean(axis=0), t.mean()
    return n, xy, tau


def _true_theta(domain: Domain, meta: dict) -> np.ndarray | None:
    reward = meta.get("true_reward")
    if not reward:
        return None
    names = domain.mdp.feature_names
    if set(reward) - set(names):
        raise UserError(f"the log's true reward names features {sorted(reward)} that the "
                        f"config's domain does not have ({', '.join(names)})")
    return np.array([float(reward.get(n, 0.0)) for n in names])


POSTERIOR_KEYS = ("prior_scale", "credible_level")


def fit_options(cfg: Config) -> FitOptions:
    """Robust-IRL's options from the ``learn`` section, field by field by name; the E-step
    in ``learn.jobs`` threads (the same fit for any number)."""
    mapping = dict(to_mapping(cfg.learn), threads=resolve_jobs(cfg.learn.jobs))
    return FitOptions.from_mapping(mapping)


def config_part(cfg: Config, method: str) -> dict:
    """The settings this stage's output depends on (the cache key's config): the sections it
    reads (domain, learn, sound, range) whole, but for what a method cannot use: the
    baselines do not run robust-IRL's fit (every ``FitOptions`` field but ``l2`` dropped),
    the oracle reads no observations, ``methods`` only lists what to run, and ``jobs`` only
    how many processes compute the same result."""
    learn = to_mapping(cfg.learn)
    learn.pop("methods")
    learn.pop("jobs")
    if method != "robust" or cfg.learn.estimate == "map":
        for name in POSTERIOR_KEYS:  # only robust-IRL's posterior mean reads them
            learn.pop(name)
    if method != "robust":
        learn.pop("estimate")
    if method != "robust":
        for name in FitOptions.__dataclass_fields__:
            if name not in ("l2", "seed"):
                learn.pop(name, None)
    if method == "oracle":
        learn.pop("observation")
    return {"method": method, "domain": to_mapping(cfg.domain), "learn": learn,
            "sound": to_mapping(cfg.sound), "range": to_mapping(cfg.range)}


def learn(input_path: str | Path, cfg: Config, methods: list[str], cache: Cache | None = None, *,
          force: bool = False, say: Callable[[str], None] = lambda m: None,
          progress=None, epochs: int | None = None) -> list[tuple[dict, Path, bool]]:
    """Run each method on one input; returns ``[(result, entry dir, cache hit)]``.

    ``epochs`` limits learning to the log's first epochs (see ``learning_data``)."""
    from ..logs.occupancy import domain_from_ingest

    cache = cache or Cache()
    ing, input_key = resolve_input(input_path, cfg, cache, force=False, say=say)
    cfg = domain_from_ingest(cfg, ing.meta)  # no map named: the map ingest read from the log
    domain = build_domain(cfg.domain)
    inputs = _Inputs(domain, ing, cfg, epochs, say)
    out = []
    for method in methods:
        part = config_part(cfg, method)
        if epochs is not None:
            part["epochs_limit"] = int(epochs)
        version = code_version(__name__)
        key = stage_key(STAGE, version, part, cfg.learn.seed, [input_key])

        def build(tmp: Path, method: str = method) -> None:
            data, calibration = inputs.get(method)
            if calibration is not None and method == "robust":  # its last fit is the method's
                outcome = calibrated_outcome(calibration)
            else:
                outcome = run_method(
                    domain.mdp, data.log_emissions, method, fit_options(cfg), data.truth,
                    progress=(lambda p: progress(method, p)) if progress else None)
            post = None
            if method == "robust" and cfg.learn.estimate == "posterior_mean":
                post = posterior_mean(domain, cfg, data.log_emissions, outcome)
                outcome = post.outcome
            boot = bootstrap_run(domain, cfg, fit_options(cfg), data.log_emissions,
                                 data.truth, method, outcome)
            result = _result(domain, cfg, ing, data, outcome, input_path)
            result.update(gains_record(cfg, calibration))
            if method == "robust":  # does the sound model explain the log? (one smoothing)
                from .model_check import check_record

                rows = np.concatenate(_full_windows(ing, cfg, epochs)[0])
                result["model_check"] = check_record(domain, ing, cfg, rows, data.log_emissions,
                                                     outcome.theta, outcome.initial, calibration)
            result["intervals"] = intervals_record(domain, boot, cfg.learn.bootstrap,
                                                   cfg.learn.bootstrap_interval)
            if method == "robust":
                result["credible"] = credible_record(domain, cfg, post)
            result["identification"] = identification_record(result.get("credible", {}),
                                                              result["intervals"])
            if boot is not None:  # timings live in seconds and details.phase_seconds only
                phases = result["details"].setdefault("phase_seconds", {})
                phases["bootstrap"] = round(boot.seconds, 3)
            _write(tmp, domain, data, outcome, result, boot, post)

        entry = cache.get_or_build(STAGE, key, build, version=version, config=part,
                                   seed=cfg.learn.seed, inputs=[input_key], force=force)
        # another process may have published the entry first: report what the cache holds,
        # but under this call's input (an entry reached from another path must not carry it)
        stored = json.loads((entry.path / "result.json").read_text())
        stored["input"] = _input_label(input_path)
        out.append((stored, entry.path, entry.hit))
    return out


class _Inputs:
    """The learning data of one input, built on first use: at the config's gains for the
    oracle (which reads no observations) and when not calibrating, else at the gains
    calibrated with the reward (``sound.calibrate``), shared by the methods."""

    def __init__(self, domain: Domain, ing: IngestResult, cfg: Config, epochs: int | None,
                 say: Callable[[str], None]):
        self.domain, self.ing, self.cfg, self.epochs = domain, ing, cfg, epochs
        self.calibrating = calibrates(cfg)
        if (cfg.sound.calibrate or cfg.sound.model == "room") and not self.calibrating:
            key = "sound.calibrate" if cfg.sound.calibrate else "sound.model=room"
            say(f"learn: warning: {key} is ignored: learn.observation is "
                f"{cfg.learn.observation}, which reads no sound")
        self._plain: tuple[LearningData, None] | None = None
        self._calibrated: tuple[LearningData, Calibration] | None = None

    def get(self, method: str) -> tuple[LearningData, Calibration | None]:
        """``(data, calibration or None)`` for ``method``."""
        if self.calibrating and method != "oracle":
            if self._calibrated is None:
                self._calibrated = calibrated_learning_data(self.domain, self.ing, self.cfg,
                                                            self.epochs)
            return self._calibrated
        if self._plain is None:
            self._plain = (learning_data(self.domain, self.ing, self.cfg,
                                         self.cfg.learn.observation, self.epochs), None)
        return self._plain


def _result(domain: Domain, cfg: Config, ing: IngestResult, data: LearningData,
            outcome: MethodOutcome, input_path) -> dict:
    names = domain.mdp.feature_names
    metrics = scores(domain.mdp, data.theta_true, outcome.theta, domain.discount)
    trace = [_json_float(x) for x in outcome.log_likelihood]
    flags = [k for k, v in metrics.items() if not math.isfinite(v)]
    if not np.all(np.isfinite(outcome.theta)):
        flags.append("theta")
    if any(x is None for x in trace):
        flags.append("log_likelihood")
    return {
        "method": outcome.method,
        "domain": domain.name,
        "kind": RESULT_KIND,
        "domain_kind": domain.kind,
        "input": _input_label(input_path),
        "observation": cfg.learn.observation if outcome.method != "oracle" else "truth",
        "estep": cfg.learn.estep if outcome.method == "robust" else None,
        "mstep": cfg.learn.mstep if outcome.method == "robust" else None,
        "optimizer": outcome.details.get("optimizer"),
        "sound_likelihood": cfg.sound.likelihood,
        "noise_std_config": cfg.sound.noise_std,
        "noise_std_estimated": _json_float(data.info["pooled_noise_std"]),
        **log_noise(ing.meta, data.info["pooled_noise_std"]),
        "gibbs_threshold": cfg.learn.gibbs_threshold
        if outcome.method == "robust" and cfg.learn.estep in ("gibbs", "ffbs") else None,
        "l2": cfg.learn.l2,
        "seed": cfg.learn.seed,
        "log_seeds": _log_seeds(ing.meta),
        "theta": {n: _json_float(t) for n, t in zip(names, outcome.theta)},
        "theta_true": None if data.theta_true is None
        else {n: float(t) for n, t in zip(names, data.theta_true)},
        **{k: _json_float(v) for k, v in metrics.items()},
        "log_likelihood": trace,
        "iterations": outcome.iterations,
        "converged": outcome.converged,
        "seconds": round(outcome.seconds, 3),
        "non_finite": flags,
        **data.info,
        "pooled_noise_std": _json_float(data.info["pooled_noise_std"]),
        "details": outcome.details,
    }


def log_noise(meta: dict, estimate: float) -> dict:
    """The sound noise a result is labelled with: ``noise_std_log``, the simulator's as its
    logs record it (``noise_std_source: "log metadata"``; every source log must record the
    same), else the ingest's pooled estimate (``"estimated"``), never the config's."""
    recorded = {(src.get("log_metadata") or {}).get("rirl", {}).get("sound_noise_std")
                for src in meta.get("sources", [])}
    if len(recorded) == 1 and None not in recorded:
        try:
            return {"noise_std_log": float(recorded.pop()), "noise_std_source": "log metadata"}
        except ValueError:
            pass
    return {"noise_std_log": _json_float(estimate), "noise_std_source": "estimated"}


def _input_label(input_path) -> str | list[str]:
    if isinstance(input_path, (list, tuple)):
        return [str(p) for p in input_path]
    return str(input_path)


def _log_seeds(meta: dict) -> list:
    """The simulator's seed of each source log (None for logs that do not record one)."""
    seeds = []
    for src in meta.get("sources", []):
        seed = (src.get("log_metadata") or {}).get("rirl", {}).get("seed")
        seeds.append(int(seed) if seed is not None and str(seed).isdigit() else None)
    return seeds


def _json_float(x):
    x = float(x)
    return x if math.isfinite(x) else None


def _write(tmp: Path, domain: Domain, data: LearningData, outcome: MethodOutcome,
           result: dict, boot: BootstrapResult | None = None,
           post: PosteriorMean | None = None) -> None:
    # allow_nan=False: a non-finite number is flagged (``non_finite``) and written as null
    (tmp / "result.json").write_text(json.dumps(result, indent=2, sort_keys=True,
                                                allow_nan=False) + "\n")
    greedy = value_iteration(domain.mdp, outcome.theta, domain.discount).policy
    soft = soft_backup(domain.mdp, outcome.theta, data.info["window_length"]).policy
    from .artifacts import save_npz

    arrays = {"greedy": greedy.astype(np.int64), "soft": soft,
              "theta": np.asarray(outcome.theta, dtype=np.float64)}
    if outcome.initial is not None:
        arrays["initial"] = outcome.initial
    if boot is not None:
        arrays["bootstrap_theta"] = boot.theta_draws
    if post is not None:
        arrays["posterior_theta"] = post.sample.draws
    save_npz(tmp / "policy.npz", **arrays)
