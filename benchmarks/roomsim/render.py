"""The scene, the patroller's drive and its sound at the learner's microphone.

What is modelled:

* **The patrol.** The domain (a ``patrol`` config: the map, the true reward, the slip) gives
  the true optimal policy; :func:`patrol_run` draws its states and actions with rirl's own
  simulator (the intended action w.p. ``1 - slip``), one decision per epoch of
  ``epoch_seconds``.
* **The robot.** A differential-drive robot (ir-sim's ``diff`` kinematics: velocity noise,
  acceleration limits, speed limits) follows a reference that moves from cell centre to
  cell centre at the cruise speed, turns in place at the turn rate and then waits, and
  holds still on a stop. A localisation error (an Ornstein-Uhlenbeck offset, a few
  centimetres, seconds of correlation) is added to the reference, and a tracking
  controller (Kanayama's) steers the robot along it: it lags when it starts, overshoots a
  little when it stops, and is rarely on a cell centre.
* **The room.** The map's free cells (and the hiding spot's doorway) extruded to the
  ceiling height: vertical walls along every free/wall cell edge, floor and ceiling as
  rectangles, one broadband absorption for every surface (pyroomacoustics ``Room`` from
  walls: the central block is a solid column, so the hallway is a ring). Each audio chunk's
  room impulse response is the exact image-source response (``ism_order``) from the
  chunk's source position to the microphone, plus the late reverberation found by ray
  tracing at the nearest point of a lattice (``tail_step``), computed once per point.
* **The sound.** Motor noise: band-limited noise (150 Hz-4 kHz) whose power is
  ``p_drive (v / v_cruise)^2 + p_turn (w / w_turn)^2 + p_idle``: loud when driving, quieter
  when turning in place, quiet when stopped. Each chunk of it (source position fixed within
  the chunk) is convolved with the chunk's response and the results overlap-added. The
  microphone adds ventilation noise (pink plus brown noise, a steady floor) and its own
  white self-noise; the sum is scaled to full scale and quantised to S16 (clipped, counted).
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from robust_irl_cli.domains import Domain, build_domain
from robust_irl_cli.logs.simulate import expert_policy, expert_run
from robust_irl_cli.settings import Config, config_from_mapping

HERE = Path(__file__).resolve().parent
SCENES = HERE / "scenes"
NS = 1_000_000_000
PINK_B = np.array([0.049922035, -0.095993537, 0.050612699, -0.004408786])
PINK_A = np.array([1.0, -2.494956002, 2.017265875, -0.522189400])


@dataclass(frozen=True)
class Robot:
    """The patroller's drive (metres, seconds, radians)."""

    cruise: float = 0.5          # m/s along a hallway: one 1 m cell per 2 s epoch
    turn_rate: float = 1.2       # rad/s turning in place (90 degrees in 1.3 s)
    v_max: float = 0.7
    w_max: float = 1.8
    accel: float = 0.6           # m/s^2
    ang_accel: float = 4.0       # rad/s^2
    noise_alpha: tuple = (0.02, 0.0, 0.05, 0.02)  # ir-sim's velocity noise
    loc_std: float = 0.06        # metres: localisation error (OU) of the reference
    loc_tau: float = 4.0         # seconds: its correlation time
    body_radius: float = 0.18
    step: float = 0.05           # s: the simulator's step (20 Hz poses)


@dataclass(frozen=True)
class Acoustics:
    """The room and the sound levels."""

    height: float = 2.5
    absorption: float = 0.22
    scattering: float = 0.15
    ism_order: int = 3
    rays: int = 1000
    tail_step: float = 0.5
    mic_height: float = 0.30
    source_height: float = 0.20
    rate: int = 16000
    chunk: int = 1600            # samples per chunk: 0.1 s
    band_hz: tuple = (150.0, 4000.0)
    p_drive: float = 1.0         # source power at cruise speed
    p_turn: float = 0.35         # ... turning at the turn rate
    p_idle: float = 0.04         # ... standing (electronics, a fan)
    level_dbfs: float = -32.0    # driving, 1 m from the microphone, direct sound only
    floor_db: float = -20.0      # ventilation noise power, relative to that level
    mic_noise_dbfs: float = -78.0


@dataclass(frozen=True)
class Scene:
    """A scene: a patrol domain's config, the robot and the room."""

    name: str
    config: Config
    domain_section: dict
    robot: Robot = field(default_factory=Robot)
    acoustics: Acoustics = field(default_factory=Acoustics)


def load_scene(name: str, overrides: dict | None = None) -> Scene:
    """``scenes/<name>.yaml``: its ``domain`` (inline or ``domain_config``, a rirl config),
    ``room`` and ``robot`` keys; ``overrides`` (``{"room": {...}, "robot": {...}}``) on top."""
    path = SCENES / f"{name}.yaml"
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in SCENES.glob("*.yaml")))
        raise SystemExit(f"no scene {name!r} (scenes: {known})")
    data = yaml.safe_load(path.read_text())
    if "domain_config" in data:
        data["domain"] = yaml.safe_load((path.parent / data["domain_config"]).read_text())["domain"]
    over = overrides or {}
    room = {**data.get("room", {}), **over.get("room", {})}
    robot = {**data.get("robot", {}), **over.get("robot", {})}
    cfg = config_from_mapping({"domain": data["domain"], "simulate": {"policy": "optimal"}})
    return Scene(name, cfg, data["domain"], Robot(**robot), Acoustics(**room))


# ----------------------------------------------------------------------------- the patrol


@dataclass(frozen=True)
class Drive:
    """The patrol: ``states (E+1,)``, ``actions (E,)`` per epoch of ``epoch_s``; the robot's
    poses ``t (N,)`` seconds from the start, ``xy (N, 2)`` metres, ``yaw (N,)``, and its
    speeds ``v``, ``w`` (from the poses' differences)."""

    states: np.ndarray
    actions: np.ndarray
    epoch_s: float
    t: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    w: np.ndarray

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position ``(n, 2)`` and speeds ``v``, ``w`` at ``times`` (linear interpolation)."""
        x = np.interp(times, self.t, self.xy[:, 0])
        y = np.interp(times, self.t, self.xy[:, 1])
        return (np.column_stack([x, y]), np.interp(times, self.t, self.v),
                np.interp(times, self.t, self.w))


def streams(seed: int) -> list[np.random.Generator]:
    """Independent random streams: the patrol, the drive, the sound, the ambient, the lidar."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence([26, int(seed)]).spawn(5)]


def patrol_run(domain: Domain, cfg: Config, epochs: int,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """States and actions of the true optimal policy, drawn with the domain's slip."""
    return expert_run(domain, expert_policy(domain, cfg), epochs, None, rng)


def reference(domain: Domain, states: np.ndarray, robot: Robot, epoch_s: float,
              t: np.ndarray) -> tuple[np.ndarray, ...]:
    """The reference pose and speeds at times ``t``: between cell centres at constant speed on
    a move, turning at ``turn_rate`` then waiting on a turn, still on a stop."""
    g = domain.geometry
    e = np.minimum((t // epoch_s).astype(np.int64), len(states) - 2)
    tau = t - e * epoch_s
    p0, p1 = g.positions[states[e]], g.positions[states[e + 1]]
    h0 = g.headings[states[e]]
    dh = np.angle(np.exp(1j * (g.headings[states[e + 1]] - h0)))
    moving = np.linalg.norm(p1 - p0, axis=1) > 1e-9
    frac = np.clip(tau / epoch_s, 0.0, 1.0)
    xy = p0 + (p1 - p0) * np.where(moving, frac, 0.0)[:, None]
    t_turn = np.abs(dh) / robot.turn_rate
    turning = (~moving) & (np.abs(dh) > 1e-9) & (tau < t_turn)
    yaw = h0 + dh * np.clip(tau / np.maximum(t_turn, 1e-9), 0.0, 1.0)
    v = np.where(moving, np.linalg.norm(p1 - p0, axis=1) / epoch_s, 0.0)
    w = np.where(turning, np.sign(dh) * robot.turn_rate, 0.0)
    return xy, yaw, v, w


def ou_offsets(n: int, dt: float, std: float, tau: float, rng: np.random.Generator) -> np.ndarray:
    """``(n, 2)`` Ornstein-Uhlenbeck offsets: stationary std ``std``, correlation ``tau``."""
    a = math.exp(-dt / tau)
    kick = rng.normal(0.0, std * math.sqrt(1 - a * a), size=(n, 2))
    out = np.empty((n, 2))
    cur = rng.normal(0.0, std, size=2)
    for i in range(n):
        cur = a * cur + kick[i]
        out[i] = cur
    return out


def _irsim_env(domain: Domain, robot: Robot, start: np.ndarray, seed: int, folder: Path):
    """An ir-sim world of the map's extent with one diff-drive robot at ``start``."""
    import irsim

    rows, cols = domain.grid_shape
    world = {
        "world": {"height": float(rows * domain.cell_size), "width": float(cols * domain.cell_size),
                  "step_time": robot.step, "sample_time": robot.step, "offset": [0, 0],
                  "collision_mode": "unobstructed"},
        "robot": [{"kinematics": {"name": "diff", "noise": True,
                                  "alpha": [float(a) for a in robot.noise_alpha]},
                   "shape": {"name": "circle", "radius": robot.body_radius},
                   "state": [float(v) for v in start],
                   "vel_min": [-robot.v_max, -robot.w_max], "vel_max": [robot.v_max, robot.w_max],
                   "acce": [robot.accel, robot.ang_accel]}],
    }
    path = folder / "world.yaml"
    path.write_text(yaml.safe_dump(world))
    return irsim.make(str(path), headless=True, log_level="ERROR", seed=int(seed))


def _control(pose: np.ndarray, ref: tuple, robot: Robot) -> np.ndarray:
    """Kanayama's tracking law: ``(v, w)`` steering ``pose`` (x, y, yaw) to the reference
    ``(x, y, yaw, v, w)``."""
    x, y, th = pose
    xr, yr, thr, vr, wr = ref
    ex = math.cos(th) * (xr - x) + math.sin(th) * (yr - y)
    ey = -math.sin(th) * (xr - x) + math.cos(th) * (yr - y)
    eth = math.atan2(math.sin(thr - th), math.cos(thr - th))
    v = vr * math.cos(eth) + 1.5 * ex
    w = wr + vr * 4.0 * ey + 3.0 * math.sin(eth)
    return np.array([[np.clip(v, -robot.v_max, robot.v_max)],
                     [np.clip(w, -robot.w_max, robot.w_max)]])


def drive(scene: Scene, domain: Domain, epochs: int, epoch_s: float, seed: int) -> Drive:
    """The patrol (:func:`patrol_run`) driven by the robot in ir-sim (see the module)."""
    rng_patrol, rng_drive = streams(seed)[:2]
    states, actions = patrol_run(domain, scene.config, epochs, rng_patrol)
    robot = scene.robot
    n = int(round(epochs * epoch_s / robot.step)) + 1
    t = np.arange(n) * robot.step
    rxy, ryaw, rv, rw = reference(domain, states, robot, epoch_s, t)
    rxy = rxy + ou_offsets(n, robot.step, robot.loc_std, robot.loc_tau, rng_drive)
    pose = np.empty((n, 3))
    start = np.array([*rxy[0], ryaw[0]])
    with tempfile.TemporaryDirectory() as tmp:
        env = _irsim_env(domain, robot, start, int(rng_drive.integers(2 ** 31)), Path(tmp))
        bot = env.robot_list[0]
        for i in range(n):
            pose[i] = np.asarray(bot.state, float).ravel()[:3]
            if i + 1 < n:
                env.step(action=_control(pose[i], (*rxy[i + 1], ryaw[i + 1], rv[i + 1],
                                                   rw[i + 1]), robot))
    yaw = np.unwrap(pose[:, 2])
    v = np.gradient(pose[:, 0], t) * np.cos(yaw) + np.gradient(pose[:, 1], t) * np.sin(yaw)
    return Drive(states, actions, epoch_s, t, pose[:, :2].copy(), yaw, v, np.gradient(yaw, t))


# ------------------------------------------------------------------------------- the room


def free_space(domain: Domain) -> np.ndarray:
    """The air of the room: the map's walkable cells and the hiding spot's doorway."""
    free = domain.grid.walkable.copy()
    free[domain.grid.hide] = True
    return free


def _edges(free: np.ndarray) -> list[tuple[tuple[float, float], tuple[float, float], tuple]]:
    """Vertical wall segments ``(p, q, outward normal)`` in cell units, map frame (y north):
    every free/wall cell edge, merged along rows and columns."""
    nr, nc = free.shape
    f = np.pad(free, 1)
    out = []
    for r in range(nr):
        for dr in (-1, 1):
            edge = f[r + 1, 1:-1] & ~f[r + 1 + dr, 1:-1]
            y = nr - r if dr == -1 else nr - r - 1
            out += [((a, y), (b, y), (0.0, float(-dr))) for a, b in _runs(edge)]
    for c in range(nc):
        for dc in (-1, 1):
            edge = f[1:-1, c + 1] & ~f[1:-1, c + 1 + dc]
            x = c if dc == -1 else c + 1
            out += [((x, nr - b), (x, nr - a), (float(dc), 0.0)) for a, b in _runs(edge)]
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, end)`` of each run of True."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _rectangles(free: np.ndarray) -> list[tuple[int, int, int, int]]:
    """The free cells as greedy rectangles ``(x0, y0, x1, y1)`` in cell units (y north)."""
    nr, nc = free.shape
    left = free.copy()
    out = []
    for r, c in zip(*np.nonzero(free)):
        if not left[r, c]:
            continue
        c1 = c
        while c1 + 1 < nc and left[r, c1 + 1]:
            c1 += 1
        r1 = r
        while r1 + 1 < nr and left[r1 + 1, c:c1 + 1].all():
            r1 += 1
        left[r:r1 + 1, c:c1 + 1] = False
        out.append((int(c), int(nr - r1 - 1), int(c1 + 1), int(nr - r)))
    return out


def room_walls(domain: Domain, ac: Acoustics) -> list:
    """pyroomacoustics walls of the extruded map (normals pointing out of the air)."""
    import pyroomacoustics as pra

    s, h = domain.cell_size, ac.height
    ox, oy, yaw = domain.grid.origin
    if yaw:
        raise ValueError("roomsim: a map placed with a yaw is not supported")
    absorb, scatter = np.array([ac.absorption]), np.array([ac.scattering])

    def wall(corners, normal, name):
        c = np.asarray(corners, float).T
        c[0], c[1] = c[0] * s + ox, c[1] * s + oy
        w = pra.wall_factory(c, absorb, scatter, name)
        if np.dot(w.normal, normal) < 0:
            w = pra.wall_factory(np.ascontiguousarray(c[:, ::-1]), absorb, scatter, name)
        return w

    free = free_space(domain)
    # corners in cells in x, y (scaled by the cell size), metres in z
    walls = [wall([(p[0], p[1], 0), (q[0], q[1], 0), (q[0], q[1], h), (p[0], p[1], h)],
                  (*n, 0.0), f"wall{i}") for i, (p, q, n) in enumerate(_edges(free))]
    for i, (x0, y0, x1, y1) in enumerate(_rectangles(free)):
        for z, nz, name in ((0.0, -1.0, "floor"), (h, 1.0, "ceiling")):
            walls.append(wall([(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)],
                              (0.0, 0.0, nz), f"{name}{i}"))
    return walls


class RoomModel:
    """Room impulse responses from source positions to the microphone (see the module)."""

    def __init__(self, domain: Domain, ac: Acoustics, seed: int = 0):
        self.domain, self.ac, self.seed = domain, ac, int(seed)
        self.walls = room_walls(domain, ac)
        self.mic = np.array([*domain.geometry.listener, ac.mic_height])
        self.tails: dict[tuple[int, int], np.ndarray] = {}

    def _room(self, ray_tracing: bool):
        import pyroomacoustics as pra

        room = pra.Room(self.walls, fs=self.ac.rate, max_order=self.ac.ism_order,
                        ray_tracing=ray_tracing, air_absorption=True)
        if ray_tracing:
            room.set_ray_tracing(n_rays=self.ac.rays, receiver_radius=0.5)
        room.add_microphone(self.mic)
        return room

    def _source(self, room, xy) -> None:
        import pyroomacoustics as pra

        room.sources.append(pra.SoundSource([float(xy[0]), float(xy[1]), self.ac.source_height]))

    def early(self, points: np.ndarray) -> list[np.ndarray]:
        """Image-source responses (``ism_order``) from ``points (n, 2)``, at once."""
        room = self._room(False)
        for p in points:
            self._source(room, p)
        room.compute_rir()
        return [np.asarray(h, float) for h in room.rir[0]]

    def tail_key(self, xy: np.ndarray) -> tuple[int, int]:
        step = self.ac.tail_step
        return int(np.floor(xy[0] / step)), int(np.floor(xy[1] / step))

    def tail(self, key: tuple[int, int]) -> np.ndarray:
        """The ray-traced late response at the lattice point ``key`` (computed once, seeded
        by the point: the same tail whatever the order of the calls)."""
        if key not in self.tails:
            import pyroomacoustics as pra

            step = self.ac.tail_step
            xy = ((key[0] + 0.5) * step, (key[1] + 0.5) * step)
            pra.random.seed(numpy=[self.seed, key[0] + 1000, key[1] + 1000],
                            libroom=(self.seed * 7919 + key[0] * 104729 + key[1]) % 2 ** 63)
            room = self._room(True)
            self._source(room, xy)
            room.compute_rir()
            full = np.asarray(room.rir[0][0], float)
            ism = self.early(np.array([xy]))[0]
            n = max(len(full), len(ism))
            self.tails[key] = np.pad(full, (0, n - len(full))) - np.pad(ism, (0, n - len(ism)))
        return self.tails[key]

    def full(self, xy: np.ndarray) -> np.ndarray:
        """The whole response at ``xy``: exact early part plus the nearest tail."""
        e, t = self.early(np.array([xy]))[0], self.tail(self.tail_key(xy))
        n = max(len(e), len(t))
        return np.pad(e, (0, n - len(e))) + np.pad(t, (0, n - len(t)))


def measure_rt60(room: RoomModel, points: np.ndarray) -> list[float]:
    """RT60 (Schroeder backward integration, T20 extrapolated to 60 dB) of the whole
    response from each of ``points``."""
    import pyroomacoustics as pra

    return [float(pra.experimental.measure_rt60(room.full(p), fs=room.ac.rate, decay_db=20))
            for p in points]


# ------------------------------------------------------------------------------ the sound


@dataclass(frozen=True)
class Audio:
    """The microphone's recording: ``pcm (n,)`` int16 at ``rate``, the chunks' start sample
    ``starts``, each chunk's mean square of ``pcm / 32768`` (``ms``), the ambient alone's
    (``ms_ambient``), the source positions and speeds per chunk, the clipped samples."""

    pcm: np.ndarray
    rate: int
    chunk: int
    ms: np.ndarray
    ms_ambient: np.ndarray
    xy: np.ndarray
    v: np.ndarray
    w: np.ndarray
    clipped: int
    gain: float


def source_power(ac: Acoustics, robot: Robot, v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The motor noise's power at speeds ``v``, ``w``."""
    return (ac.p_drive * (v / robot.cruise) ** 2 + ac.p_turn * (w / robot.turn_rate) ** 2
            + ac.p_idle)


def _band_noise(n: int, ac: Acoustics, rng: np.random.Generator) -> np.ndarray:
    """Unit-power band-limited noise (``band_hz``)."""
    from scipy.signal import butter, sosfilt

    sos = butter(4, ac.band_hz, btype="bandpass", fs=ac.rate, output="sos")
    x = sosfilt(sos, rng.standard_normal(n + 2048))[2048:]
    return x / np.sqrt(np.mean(x ** 2))


def ambient(n: int, ac: Acoustics, rng: np.random.Generator) -> np.ndarray:
    """Unit-power ventilation noise: pink noise plus a brown (1/f^2) rumble, high-passed at
    30 Hz."""
    from scipy.signal import butter, lfilter, sosfilt

    pink = lfilter(PINK_B, PINK_A, rng.standard_normal(n + 4096))
    brown = np.cumsum(rng.standard_normal(n + 4096))
    sos = butter(2, 30.0, btype="highpass", fs=ac.rate, output="sos")
    brown = sosfilt(sos, brown)
    pink, brown = pink[4096:], brown[4096:]
    x = pink / pink.std() + 0.5 * brown / brown.std()
    return x / np.sqrt(np.mean(x ** 2))


def render(scene: Scene, room: RoomModel, run: Drive, seed: int, batch: int = 200) -> Audio:
    """The recording of the whole run (see the module), chunk by chunk."""
    ac, rng_sound, rng_amb = scene.acoustics, *streams(seed)[2:4]
    n_chunks = int(run.t[-1] * ac.rate) // ac.chunk
    n = n_chunks * ac.chunk
    times = np.arange(n) / ac.rate
    _, v_s, w_s = run.at(times)
    src = _band_noise(n, ac, rng_sound) * np.sqrt(source_power(ac, scene.robot, v_s, w_s))
    mids = (np.arange(n_chunks) + 0.5) * ac.chunk / ac.rate
    xy, v, w = run.at(mids)
    wet = np.zeros(n + (1 << 15))
    for b0 in range(0, n_chunks, batch):
        rirs = room.early(xy[b0:b0 + batch])
        for k, h in enumerate(rirs):
            c = b0 + k
            wet = _add_chunk(wet, src[c * ac.chunk:(c + 1) * ac.chunk], h,
                             room.tail(room.tail_key(xy[c])), c * ac.chunk)
    wet = wet[:n]
    # pyroomacoustics' direct sound has amplitude 1 / r: at 1 m and cruise speed its power is
    # p_drive, which the gain puts at level_dbfs
    gain = math.sqrt(10 ** (ac.level_dbfs / 10) / ac.p_drive)
    amb = ambient(n, ac, rng_amb) * math.sqrt(10 ** ((ac.level_dbfs + ac.floor_db) / 10))
    amb = amb + rng_amb.standard_normal(n) * math.sqrt(10 ** (ac.mic_noise_dbfs / 10))
    x = gain * wet + amb
    pcm_f = np.rint(x * 32768.0)
    clipped = int(np.count_nonzero((pcm_f > 32767) | (pcm_f < -32768)))
    pcm = np.clip(pcm_f, -32768, 32767).astype(np.int16)
    ms = np.mean((pcm.astype(np.float64) / 32768.0).reshape(n_chunks, ac.chunk) ** 2, axis=1)
    ms_amb = np.mean(amb.reshape(n_chunks, ac.chunk) ** 2, axis=1)
    return Audio(pcm, ac.rate, ac.chunk, ms, ms_amb, xy, v, w, clipped, gain)


def _add_chunk(out: np.ndarray, x: np.ndarray, early: np.ndarray, tail: np.ndarray,
               at: int) -> np.ndarray:
    """Overlap-add ``x * (early + tail)`` at sample ``at`` (``out`` grows when needed)."""
    from scipy.signal import fftconvolve

    n = max(len(early), len(tail))
    h = np.pad(early, (0, n - len(early))) + np.pad(tail, (0, n - len(tail)))
    y = fftconvolve(x, h)
    if at + len(y) > len(out):
        out = np.concatenate([out, np.zeros(at + len(y) - len(out) + (1 << 15))])
    out[at:at + len(y)] += y
    return out


def build(scene: Scene) -> Domain:
    """The scene's domain."""
    return build_domain(scene.config.domain)
