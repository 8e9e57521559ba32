"""The report's figures, each readable on its own: titles, labelled axes with units, legends,
95% confidence bands."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from .labels import result_noise

NOISE_LABEL = "sound noise std (intensity units; a source of loudness 1 gives 1 at 1 m)"
STYLE = {"robust": "tab:blue", "mlt": "tab:red", "viterbi": "tab:purple", "oracle": "tab:green"}


def _label(row) -> str:
    if row["method"] == "oracle":
        return "oracle (true trajectories)"
    if row["method"] == "robust":
        return f"robust-IRL ({row['estep']} E-step)"
    names = {"mlt": "most likely trajectory", "viterbi": "Viterbi hard-EM"}
    return names.get(row["method"], row["method"])


def _band(ax, x, mean, low, high, label, color=None, marker="o"):
    line, = ax.plot(x, mean, marker=marker, label=label, color=color)
    ok = np.isfinite(low) & np.isfinite(high)
    if ok.any():
        ax.fill_between(np.asarray(x)[ok], np.asarray(low)[ok], np.asarray(high)[ok],
                        color=line.get_color(), alpha=0.2, lw=0)


def _main_observation(t: pd.DataFrame) -> str | None:
    obs = t.loc[t["method"] != "oracle", "observation"]
    return None if obs.empty else obs.value_counts().sort_index().idxmax()


def _log_x(ax, x) -> None:
    """Log scale for wide positive ranges, with the measured values as the ticks."""
    x = np.unique(np.asarray(x, dtype=float))
    if np.all(x > 0) and x.max() / x.min() >= 20:
        ax.set_xscale("log")
    ax.set_xticks(x, [f"{v:g}" for v in x])
    ax.minorticks_off()


def ile_vs_noise(table: pd.DataFrame, domain: str):
    """ILE (mean, 95% CI) against sound noise per method, for the domain's main observation
    model."""
    t = table[(table["domain"] == domain)]
    main = _main_observation(t)
    t = t[(t["observation"] == main) | (t["method"] == "oracle")]
    t = t[~t["estep"].str.startswith("gibbs eps=") | (t["method"] != "robust")
          | (t["estep"] == _default_gibbs(t))]
    if t.empty or t["noise"].nunique() < 2:
        return None
    fig, ax = plt.subplots(figsize=(7, 4.2))
    mixed = t["settings"].nunique() > 1 if "settings" in t else False
    keys = [t.apply(_label, axis=1)] + ([t["settings"]] if mixed else [])
    for key, g in sorted(t.groupby(keys), key=lambda kg: str(kg[0])):
        label = " | ".join(key) if isinstance(key, tuple) else key
        g = g.sort_values("noise")
        method = g["method"].iloc[0]
        gibbs = method == "robust" and "gibbs" in label
        _band(ax, g["noise"], g["ile_mean"], g["ile_ci_low"], g["ile_ci_high"], label,
              "tab:cyan" if gibbs else STYLE.get(method), marker="s" if gibbs else "o")
    _log_x(ax, t["noise"])
    lo, hi = int(t["n_seeds"].min()), int(t["n_seeds"].max())
    seeds = f"{lo} seeds" if lo == hi else f"{lo} to {hi} seeds"
    ax.set_xlabel(NOISE_LABEL)
    ax.set_ylabel("ILE  (sum over states of V* - V^learned)")
    ax.set_title(f"{domain}: inverse learning error against sound noise\n"
                 f"(observation: {main}; mean and 95% interval over {seeds})")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def _default_gibbs(t: pd.DataFrame) -> str:
    """The Gibbs setting measured at the most noise levels (the noise sweep's)."""
    g = t[t["estep"].str.startswith("gibbs eps=")]
    if g.empty:
        return ""
    levels = g.groupby("estep")["noise"].nunique()
    return sorted(levels[levels == levels.max()].index)[0]


def ile_vs_threshold(table: pd.DataFrame, domain: str):
    """Robust-IRL's ILE against the Gibbs E-step's convergence threshold, one line per noise
    level."""
    t = table[(table["domain"] == domain) & (table["method"] == "robust")
              & table["estep"].str.startswith("gibbs eps=")].copy()
    if t["estep"].nunique() < 2:
        return None
    t["threshold"] = t["estep"].str.replace("gibbs eps=", "").astype(float)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for (obs, noise), g in t.groupby(["observation", "noise"]):
        g = g.sort_values("threshold")
        _band(ax, g["threshold"], g["ile_mean"], g["ile_ci_low"], g["ile_ci_high"],
              f"{obs}, noise {noise:g}")
    ax.set_xscale("log")
    ax.invert_xaxis()
    ax.set_xlabel("Gibbs convergence threshold epsilon "
                  "(relative change of the feature expectation)")
    ax.set_ylabel("ILE")
    ax.set_title(f"{domain}: robust-IRL with the Gibbs E-step, ILE against its threshold\n"
                 "(tighter to the right; mean and 95% CI over seeds)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def observation_models(table: pd.DataFrame, domain: str):
    """Robust-IRL (exact E-step) with each observation model, ILE against noise."""
    t = table[(table["domain"] == domain) & (table["method"] == "robust")
              & (table["estep"] == "exact")]
    if t["observation"].nunique() < 2 or t["noise"].nunique() < 2:
        return None
    names = {"sound": "sound (samples likelihood)",
             "sound-params": "sound (paper's params likelihood)",
             "range": "range only", "fused": "fused sound + range",
             "fused-params": "fused, params likelihood"}
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for obs, g in t.groupby("observation"):
        g = g.sort_values("noise")
        _band(ax, g["noise"], g["ile_mean"], g["ile_ci_low"], g["ile_ci_high"], names.get(obs, obs))
    _log_x(ax, t["noise"])
    ax.set_xlabel(NOISE_LABEL)
    ax.set_ylabel("ILE")
    ax.set_title(f"{domain}: robust-IRL's observation models against sound noise\n"
                 "(exact E-step; mean and 95% CI over seeds)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def _noise(r: dict) -> float:
    value = result_noise(r).value
    return value if math.isfinite(value) else 0.0


def em_traces(results: list[dict], domain: str, limit: int = 12):
    """EM's objective per iteration for robust-IRL runs with the exact E-step (whose EM must
    not decrease it), relative to each run's final value."""
    runs = [r for r in results if r.get("domain") == domain and r["method"] == "robust"
            and r.get("estep") == "exact" and len(r.get("log_likelihood") or []) >= 2]
    if not runs:
        return None
    runs = sorted(runs, key=lambda r: (_noise(r), str(r.get("log_seeds"))))
    picks = runs[:: max(1, math.ceil(len(runs) / limit))][:limit]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for r in picks:
        ll = np.asarray(r["log_likelihood"], dtype=float)
        per_epoch = (ll - ll[-1]) / max(1, r.get("epochs_used") or 1)
        ax.plot(np.arange(len(ll)), per_epoch, lw=1,
                label=f"noise {result_noise(r).text()}, log seed {r.get('log_seeds')}")
    ax.set_yscale("symlog", linthresh=1e-4)
    ax.set_xlabel("EM iteration")
    ax.set_ylabel("(objective - final objective) / epochs  (nats per epoch)")
    mstep = sorted({str(r.get("mstep")) for r in picks})
    ax.set_title(f"{domain}: robust-IRL's EM objective per iteration\n"
                 f"(exact E-step, {'/'.join(mstep)} M-step; must not decrease)")
    ax.legend(fontsize=6, ncol=2)
    ax.grid(alpha=0.3)
    return fig


def weights(results: list[dict], domain: str):
    """Learned against true reward weights, each scaled to unit norm (ILE is scale-free)."""
    rows = [r for r in results if r.get("theta_true") and r.get("domain") == domain]
    if not rows:
        return None
    names = list(rows[0]["theta_true"])
    fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3.8), squeeze=False)
    methods = sorted({r["method"] for r in rows})
    for j, name in enumerate(names):
        ax = axes[0, j]
        for k, m in enumerate(methods):
            vals = []
            for r in rows:
                if r["method"] != m or name not in r["theta"]:
                    continue
                th = np.array(list(r["theta"].values()), dtype=float)
                norm = np.linalg.norm(th)
                vals.append(r["theta"][name] / norm if norm > 0 else 0.0)
            true = np.array(list(rows[0]["theta_true"].values()), dtype=float)
            ax.scatter(np.full(len(vals), k) + np.linspace(-0.2, 0.2, len(vals)), vals, s=10,
                       color=STYLE.get(m), label=m)
        t = rows[0]["theta_true"][name] / np.linalg.norm(true)
        ax.axhline(t, color="black", ls="--", lw=1, label="true (unit norm)")
        ax.set_xticks(range(len(methods)), methods)
        ax.set_ylabel(f"{name} weight / |theta|")
        ax.set_title(name)
        ax.grid(alpha=0.3)
    for ax in axes[0]:
        ax.legend(fontsize=7)
    fig.suptitle(f"{domain}: learned reward weights (unit norm) against the true weights; "
                 "one dot per run, spread sideways so that equal values stay visible")
    fig.tight_layout()
    return fig


def theta_intervals(table: pd.DataFrame, domain: str, limit: int = 8):
    """Each learned weight with its bootstrap interval (error bar), per method, and the true
    weight where known (``stages.theta_table``'s table). Left: the weights; right: the
    direction ``theta / |theta|`` (what the data identify for a near-deterministic expert).
    At most ``limit`` results (the first by method, noise and seed; the title says so)."""
    t = table[table["domain"] == domain]
    if t.empty:
        return None
    features = list(dict.fromkeys(t["feature"]))
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), squeeze=False)
    runs = t.groupby(["method", "noise", "seed", "result"], sort=True, dropna=False)
    every = list(runs.groups)
    keys = every[:limit]
    width = 0.8 / max(1, len(keys))
    for panel, (est, lo, hi, what) in enumerate((
            ("estimate", "ci_low", "ci_high", "weight"),
            ("direction", "direction_low", "direction_high", "weight / |theta|"))):
        ax = axes[0, panel]
        seen = set()
        for j, key in enumerate(keys):
            g = runs.get_group(key).set_index("feature").reindex(features)
            x = np.arange(len(features)) + (j - (len(keys) - 1) / 2) * width
            y = g[est].to_numpy(dtype=float)
            err = np.abs(np.vstack([y - g[lo].to_numpy(dtype=float),
                                    g[hi].to_numpy(dtype=float) - y]))
            label = _label({"method": key[0], "estep": "exact"}) if key[0] not in seen else None
            seen.add(key[0])
            ax.errorbar(x, y, yerr=np.where(np.isfinite(err), err, 0.0), fmt="o", capsize=3,
                        color=STYLE.get(key[0]), label=label)
        true = t.drop_duplicates("feature").set_index("feature").reindex(features)["true"]
        if np.isfinite(true.to_numpy(dtype=float)).any():
            tv = true.to_numpy(dtype=float)
            if panel == 1:
                tv = tv / np.linalg.norm(tv[np.isfinite(tv)])
            ax.scatter(np.arange(len(features)), tv, marker="x", s=80, color="black",
                       zorder=5, label="true")
        ax.axhline(0, color="grey", lw=0.8)
        ax.set_xticks(range(len(features)), features)
        ax.set_ylabel(what)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    level = "bootstrap intervals over windows" if np.isfinite(t["ci_low"]).any() \
        else "no intervals computed (learn.bootstrap 0)"
    shown = "" if len(keys) == len(every) else f" (the first {len(keys)} of {len(every)} results)"
    fig.suptitle(f"{domain}: learned reward weights, {level}{shown}")
    fig.tight_layout()
    return fig


def position_posterior(post, noise: str | None = None):
    """Heatmap of P(place | observations) over epochs with the true path drawn over it."""
    t, c = post.probs.shape
    fig, ax = plt.subplots(figsize=(min(14, 4 + t * 0.08), max(3.5, c * 0.12 + 1.5)))
    im = ax.imshow(post.probs.T, aspect="auto", origin="lower", cmap="magma", vmin=0, vmax=1,
                   extent=(-0.5, t - 0.5, -0.5, c - 0.5), interpolation="nearest")
    ok = post.true_place >= 0
    if ok.any():
        ax.plot(np.flatnonzero(ok), post.true_place[ok], ".", color="cyan", ms=3,
                label="true position")
        ax.legend(loc="upper right", fontsize=8)
    step = max(1, c // 12)
    ax.set_yticks(range(0, c, step), post.place_labels[::step], fontsize=7)
    ax.set_xlabel("decision epoch")
    ax.set_ylabel("cell r<row>c<col> (row 0 at the top), in the learned route's order"
                  if "x=" not in post.place_labels[0] else "corridor cell")
    where = f", sound noise {noise}" if noise is not None else ""
    part = ("the whole log" if post.epochs_shown == post.epochs_total
            else f"epochs 0-{post.epochs_shown - 1} of {post.epochs_total}")
    ax.set_title(f"{post.domain}: posterior over the expert's position, {part} "
                 f"({post.method} policy{where})")
    fig.colorbar(im, ax=ax, label="posterior probability")
    return fig


def visit_frequencies(post):
    """Share of the log's epochs in each cell: by the posterior (what the observations say,
    under the learned policy) against the learned soft policy's own prediction."""
    c = len(post.place_labels)
    fig, ax = plt.subplots(figsize=(min(16, 4 + c * 0.18), 3.8))
    x = np.arange(c)
    ax.bar(x - 0.2, post.visits_posterior, width=0.4, color="tab:blue",
           label=f"posterior (the log's {post.epochs_total} epochs)")
    ax.bar(x + 0.2, post.visits_policy, width=0.4, color="tab:orange",
           label="learned policy's prediction")
    step = max(1, c // 30)
    ax.set_xticks(x[::step], post.place_labels[::step], rotation=90, fontsize=7)
    ax.set_xlabel("cell r<row>c<col> (row 0 at the top), in the learned route's order"
                  if "x=" not in post.place_labels[0] else "corridor cell")
    ax.set_ylabel("share of epochs")
    ax.set_title(f"{post.domain}: where the patroller spends its time ({post.method} policy)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return fig
