"""Why the room model places the patroller where it does, on a roomsim log with its truth.

``python -m benchmarks.roomsim.diagnose TRUTH.json LEARN [--method robust] [--veto 12]``,
``LEARN`` a learn entry of ``sound.model: room`` (or a folder of them, as ``score``). Prints
JSON with the diagnoses the README's "Sensors in a real room" quotes:

* ``veto``: under the room the entry calibrated (its outlier share as learned, and with it
  set to 0) and under the room alone fitted at the true motions (below), the share of
  epochs whose true motion's sound log-likelihood lies more than ``--veto`` nats below
  the best motion's: one such epoch breaks the chain of positions
  between two sightings.
* ``ceiling``: the most probable cell against the true one (``score.hit_rates``) when the
  room is fitted at the true motions (``sound_room_fit.room_m_step`` with the truth's
  motions as a one-hot posterior; ``room_alone`` with outliers off, ``room_outliers`` with
  the outlier share learned there too, by EM to its fixed point) and the chain runs under
  a sharp true policy (the true reward's optimal action with probability 0.999), from the
  fused emissions, the sound alone and the range finder alone: about as well as the model
  can place the patroller on this log whatever the learning does.
* ``objective``: J, robust-IRL's objective with the reward refitted (``learn``'s fit
  options), at the room the entry calibrated and at the rooms fitted at the true motions.
  A room at the true motions with the higher J says that the calibration's alternation
  stopped in a worse basin (a search failure, not the model's).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from robust_irl_cli.core.planning import value_iteration
from robust_irl_cli.inference.motion_form import MotionLogEmissions
from robust_irl_cli.irl.fit import robust_irl
from robust_irl_cli.sensors.observation import support_motions
from robust_irl_cli.sensors.sound_outliers import OUTLIER_START
from robust_irl_cli.sensors.sound_room import RoomSound, SoundSamples
from robust_irl_cli.sensors.sound_room_fit import FREE, room_m_step
from robust_irl_cli.stages.calibration import room_emission_model
from robust_irl_cli.stages.learn import _full_windows, _range_motion_part, fit_options
from robust_irl_cli.stages.posterior import learned_model

from .score import entry_inputs, find_entry, hit_rates, state_probs, truth_epochs

SHARP = 0.999  # the true action's probability in the "sharp true policy"


def true_motions(dom, truth: dict, j: np.ndarray) -> np.ndarray:
    """``(T,)`` the support motion (``support_motions``' index) of each truth epoch ``j``
    (-1 where ``j`` is -1 or the truth's step is not in the support)."""
    names = {n: i for i, n in enumerate(dom.mdp.state_names)}
    s, _, s_next = dom.mdp.support()
    motion_of = dict(zip(zip(s.tolist(), s_next.tolist()),
                         support_motions(dom).index.tolist()))
    out = np.full(len(j), -1)
    for t, k in enumerate(j):
        if k >= 0:
            pair = (names[truth["state_names"][k]], names[truth["state_names"][k + 1]])
            out[t] = motion_of.get(pair, -1)
    return out


def veto_share(ll: np.ndarray, truth_u: np.ndarray, veto: float) -> float:
    """The share of epochs with a known true motion whose ``ll (T, M)`` at it lies more than
    ``veto`` nats below the epoch's best."""
    ok = truth_u >= 0
    gap = ll[ok].max(axis=1) - ll[ok, truth_u[ok]]
    return float(np.mean(gap > veto))


def sharp_policy(dom, theta: np.ndarray) -> np.ndarray:
    """``(S, A)``: the true reward's optimal action with probability ``SHARP``."""
    greedy = value_iteration(dom.mdp, theta, dom.discount).policy
    actions = dom.mdp.num_actions
    policy = np.full((dom.mdp.num_states, actions), (1 - SHARP) / (actions - 1))
    policy[np.arange(dom.mdp.num_states), greedy] = SHARP
    return policy


def at_true_motions(known: SoundSamples, model, onehot: np.ndarray, start: RoomSound,
                    ok: np.ndarray, rounds: int = 100) -> RoomSound:
    """The room fitted at the true motions ``onehot (T', M)`` of the epochs ``ok``, from
    ``start``; with an outlier share above 0, EM's steps (``room_m_step``) to a share that
    moves by less than 1e-5."""
    free = FREE if start.outlier > 0 else tuple(f for f in FREE if f != "outlier")
    background = None if model.background is None else model.background[ok]
    room = start
    for _ in range(rounds if start.outlier > 0 else 1):
        new = room_m_step(known, model.paths, room, onehot, free=free,
                          background=background).room
        done = abs(new.outlier - room.outlier) < 1e-5
        room = new
        if done:
            break
    return room


def hit_by_sensor(dom, model, room: RoomSound, policy: np.ndarray, rows: np.ndarray, ing,
                  truth: dict, windows: int) -> dict:
    """``score.hit_rates`` of the smoothed chain under ``policy`` from the fused emissions
    at ``room``, the sound alone and the range finder alone."""
    sound = model.sound_log_likelihood(room)
    out = {}
    for name, per_motion in (("fused", sound + model.other), ("sound", sound),
                             ("range", model.other)):
        log_e = MotionLogEmissions(per_motion.reshape(windows, -1, per_motion.shape[1]),
                                   model.index)
        out[name] = hit_rates(state_probs(dom, policy, log_e), rows, ing.epochs, dom, truth)
    return out


def diagnose(truth_path: Path, learn: Path, method: str = "robust", veto: float = 12.0
             ) -> dict:
    """The diagnoses of one learn entry (module docstring)."""
    truth = json.loads(Path(truth_path).read_text())
    entry = find_entry(Path(learn), method)
    ing, cfg = entry_inputs(entry)
    if cfg.sound.model != "room":
        raise SystemExit(f"{entry}: not a room-model learn (sound.model {cfg.sound.model})")
    dom = learned_model(entry).domain
    cal = json.loads((entry / "result.json").read_text())["sound_calibration"]["room"]
    learned = RoomSound(**{**cal, "gains": tuple(cal["gains"])})
    full, _, _ = _full_windows(ing, cfg, None)
    rows = np.concatenate(full)
    model = room_emission_model(dom, ing, cfg, "fused", rows, len(full),
                                lambda m: _range_motion_part(dom, ing, cfg, rows, m))
    j = truth_epochs(ing.epochs, rows, truth)
    truth_u = true_motions(dom, truth, j)
    ok = truth_u >= 0
    alone = replace(learned, outlier=0.0)
    onehot = np.zeros((int(ok.sum()), len(model.paths.kind)))
    onehot[np.arange(len(onehot)), truth_u[ok]] = 1.0
    known = SoundSamples(*(x[ok] for x in model.samples[:5]), model.samples.law)
    rooms = {"room_alone": at_true_motions(known, model, onehot, alone, ok),
             "room_outliers": at_true_motions(known, model, onehot,
                                              replace(learned, outlier=OUTLIER_START), ok)}
    vetoes = {"nats": veto, "epochs": int(ok.sum()), "outlier_share": learned.outlier,
              **{name: veto_share(model.sound_log_likelihood(room), truth_u, veto)
                 for name, room in (("learned", learned), ("learned_outliers_off", alone),
                                    ("room_alone_at_true_motions", rooms["room_alone"]))}}
    theta = np.array([truth["reward"][f] for f in dom.mdp.feature_names])
    policy = sharp_policy(dom, theta)
    ceiling = {name: hit_by_sensor(dom, model, room, policy, rows, ing, truth, len(full))
               for name, room in rooms.items()}
    options = fit_options(cfg)
    objective = {name: float(robust_irl(dom.mdp, model.log_emissions(room), options)
                             .objective[-1])
                 for name, room in {"learned": learned, **rooms}.items()}
    return {"truth": str(truth_path), "entry": str(entry), "veto": vetoes,
            "ceiling": ceiling, "objective": objective,
            "rooms_at_true_motions": {k: r.as_dict() for k, r in rooms.items()}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.roomsim.diagnose",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("truth", type=Path)
    ap.add_argument("learn", type=Path)
    ap.add_argument("--method", default="robust")
    ap.add_argument("--veto", type=float, default=12.0, help="nats (default 12)")
    args = ap.parse_args(argv)
    print(json.dumps(diagnose(args.truth, args.learn, args.method, args.veto), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
