"""The sound stream's health (logs.sound_health): clipped and silent audio chunks counted per
chunk against a brute-force count over the PCM, the ambient floor of a Float32 log, the
non-positive readings, and entries from before the flags."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from mcap.writer import Writer
from paths import CORRIDOR_YAML, PATROL_YAML
from test_logs_bad_input import write_custom

from robust_irl_cli.logs import ros2
from robust_irl_cli.logs import sound_health as sh
from robust_irl_cli.logs.mcap_read import scan_log
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.artifacts import save_npz
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
from robust_irl_cli.stages.ingest_result import CLIPPED, NON_POSITIVE, SILENT

NS = 1_000_000_000
T0 = 1_700_000_000 * NS
# a loud source: full scale is intensity 0.5, which the patroller passes within 1.4 m
LOUD_AUDIO = ["sound.raw_audio=true", "ingest.sound_source=audio", "sound.audio_reference=0.5",
              "sound.noise_std=0", "ingest.check_clock=false"]


def _rows(offsets: np.ndarray) -> np.ndarray:
    return np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))


def _per_row(res, bit: int) -> np.ndarray:
    return np.bincount(_rows(res.sound_offsets), weights=(res.sound_flag_bits & bit) > 0,
                       minlength=len(res.epochs)).astype(np.int64)


# -- the pure rules ---------------------------------------------------------------------------
@pytest.mark.parametrize(("name", "dtype", "scale", "offset", "rail"), [
    ("int16_data", "<i2", 2 ** 15, 0, 2 ** 15 - 1), ("int8_data", "i1", 2 ** 7, 0, 2 ** 7 - 1),
    ("uint8_data", "u1", 128, 128, 127), ("int24_data", "<i4", 2 ** 23, 0, 2 ** 23 - 1),
    ("int32_data", "<i4", 2 ** 31, 0, 2 ** 31 - 1),
])
def test_full_scale_is_one_lsb_from_the_rail_in_codes_and_scaled(name, dtype, scale, offset,
                                                                  rail):
    lo = -rail - 1 if name != "int24_data" else -rail  # int16 -32768 etc. (int24: 24-bit codes)
    codes = np.array([[offset, offset + rail - 1, offset + rail, offset - rail + 1],
                      [offset + lo, offset - rail, offset + 1, offset]]).astype(dtype)
    assert sh.full_scale_counts(codes, name).tolist() == [1, 2]
    for row, want in zip(codes, (1, 2)):
        assert sh.full_scale_count((row.astype(np.float64) - offset) / scale, name) == want


def test_float_full_scale():
    # 0.999998 (as float32) is more than 1e-6 below full scale; 0.99999994 is the float32 below 1
    x = np.array([[0.5, 0.999998, 0.99999994, -1.0], [np.nan, 1.5, 0.0, -0.99999]], "<f4")
    assert sh.full_scale_counts(x, "float32_data").tolist() == [2, 1]
    assert [sh.full_scale_count(r.astype(np.float64), "float32_data") for r in x] == [2, 1]


def test_flags_floor_and_noise_law_of_arrays():
    rng = np.random.default_rng(0)
    epoch = np.repeat(np.arange(100), 50)
    level = np.where(np.arange(100) < 10, 0.0, 1.0)[epoch]  # 10 epochs with the source far
    y = (0.2 + level) * rng.gamma(400.0, 1 / 400.0, epoch.size)
    full = np.zeros(epoch.size, np.int64)
    full[[3, 4000]] = [1, 512]
    y[7] = 0.0
    flags = sh.sample_flags(y, full)
    assert flags[3] == flags[4000] == CLIPPED and flags[7] == SILENT | NON_POSITIVE
    assert np.count_nonzero(flags) == 3
    rec = sh.health_record(epoch, y, flags, full, 100, "audio")
    assert rec["clipped"] == 2 and rec["full_scale_pcm_samples"] == 513
    assert rec["silent_chunks"] == 1 and rec["non_positive"] == 1
    assert rec["noise_law"] == "power"  # digital silence is not noise
    fl = rec["floor"]
    assert fl["quiet_epochs"] == 10 and fl["samples"] == 500 - 2  # less the clipped and silent
    assert 0.18 < fl["n0"] < 0.2 and fl["share_of_median"] == pytest.approx(fl["n0"] / 1.2,
                                                                               rel=0.02)
    assert "2 of 5000 audio chunks clipped" in sh.notable(rec)
    assert sh.noise_law(0, 10) == "power" and sh.noise_law(1, 1000) == "unclear"
    assert sh.noise_law(10, 1000) == "additive"
    assert sh.floor_estimate(epoch[:0], y[:0], y[:0] > 0, 3)["n0"] is None
    assert sh.notable(sh.health_record(epoch, y, sh.sample_flags(y, None), None, 100, "i")) \
        .startswith("1 of 5000 readings are <= 0")


@pytest.mark.parametrize("name", sorted(sh.FULL_SCALE))
def test_vectorised_counts_equal_a_per_sample_count(name):
    from robust_irl_cli.logs.bulk import AUDIO_ARRAYS, SCALES

    kind = [a[0] for a in AUDIO_ARRAYS].index(name)
    dtype, scale = AUDIO_ARRAYS[kind][1], SCALES[kind]
    offset = 128 if name == "uint8_data" else 0
    rng = np.random.default_rng(kind)
    top = 1.0 if name == "float32_data" else (2 ** 23 if name == "int24_data" else scale)
    x = rng.uniform(-0.5, 0.5, size=(200, 64)) * top
    rails = rng.integers(0, 200, 30)
    x[rails, rng.integers(0, 64, 30)] = rng.choice([-1.0, 1.0], 30) * top
    x[rails[:10], 0] = (1 - 2e-6 if name == "float32_data" else 1 - 1 / top) * top
    if name == "float32_data":
        x[5, 3] = np.nan
        codes = x.astype("<f4")
    else:
        codes = np.clip(np.rint(x) + offset, -top + offset, top - 1 + offset).astype(dtype)
    scaled = (codes.astype(np.float64) - offset) / scale
    want = [sh.full_scale_count(r, name) for r in scaled]
    assert sh.full_scale_counts(codes, name).tolist() == want and sum(want) >= 20


def test_floor_of_uneven_epochs_equals_a_per_epoch_median():
    rng = np.random.default_rng(2)
    counts = rng.integers(0, 30, 50)
    counts[7] = 5000  # far wider than the others: the sorted fallback
    epoch = np.repeat(np.arange(50), counts)
    y = rng.gamma(2.0, 1.0, epoch.size) * (1 + np.arange(50) % 5)[epoch]
    narrow = epoch != 7  # the padded rows
    for e, v in ((epoch, y), (epoch[narrow], y[narrow])):
        med = {i: np.median(v[e == i]) for i in np.unique(e)}
        quiet = sorted(med, key=lambda i: (med[i], i))[:int(np.ceil(0.1 * len(med)))]
        want = np.quantile(v[np.isin(e, quiet)], 0.05)
        fl = sh.floor_estimate(e, v, np.ones(e.size, bool), 50)
        assert fl["n0"] == want and fl["median_epoch_reading"] == np.median(list(med.values()))
        shuffled = rng.permutation(e.size)
        assert sh.floor_estimate(e[shuffled], v[shuffled], np.ones(e.size, bool), 50) == fl


# -- raw audio: typed AudioStamped from the simulator (the bulk path) -------------------------
def _brute_force_clips(log, t0: int, d_ns: int, n_epochs: int):
    """Per epoch, chunks with a sample at |x| >= 32767 and samples there, from the PCM as a
    third-party decoder (mcap_ros2) reads it."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    chunks, samples = np.zeros(n_epochs, np.int64), 0
    with open(log, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _ch, _m, dec in reader.iter_decoded_messages(topics=["/rirl/audio"]):
            pcm = np.asarray(dec.audio.audio_data.int16_data, dtype=np.int64)
            stamp = dec.header.stamp.sec * NS + dec.header.stamp.nanosec
            mid = stamp + int(round(pcm.size / dec.audio.info.rate * 1e9)) // 2
            hits = int(np.count_nonzero(np.abs(pcm) >= 32767))
            samples += hits
            chunks[(mid - t0) // d_ns] += hits > 0
    return chunks, samples


@pytest.fixture(scope="module")
def loud_log(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("loud")
    cfg = load_config(PATROL_YAML, LOUD_AUDIO)
    log = tmp / "loud.mcap"
    write_log(cfg, 3, log, epochs=40)
    return cfg, log


def test_clipped_chunks_equal_a_brute_force_count_over_the_pcm(loud_log, tmp_path, capsys):
    cfg, log = loud_log
    said = []
    res = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c"), progress=said.append))
    src = res.meta["sources"][0]
    rec = src["sound_health"]
    assert src["sound_samples"]["kept"] == src["sound_samples"]["received"]  # every chunk kept
    chunks, samples = _brute_force_clips(log, src["t0_ns"], int(round(src["epoch_seconds"] * NS)),
                                         len(res.epochs))
    assert chunks.sum() > 20 and chunks.sum() < rec["samples"] / 2  # some clip, not all
    assert np.array_equal(_per_row(res, CLIPPED), chunks)
    assert rec["clipped"] == chunks.sum() and rec["full_scale_pcm_samples"] == samples
    assert rec["clipped_share"] == pytest.approx(chunks.sum() / len(res.sound_intensity))
    assert rec["silent_chunks"] == 0 and rec["non_positive"] == 0 and rec["noise_law"] == "power"
    # clipped chunks read at most full scale (their mean square is a lower bound)
    clipped = (res.sound_flag_bits & CLIPPED) > 0
    assert res.sound_intensity[clipped].min() > 0.49 and res.sound_intensity[~clipped].max() < 0.5
    # the accessor the learning side reads, and the line that says it
    row = int(np.flatnonzero(chunks)[0])
    assert np.array_equal(res.sound_usable(row), (res.sound_flags(row) & CLIPPED) == 0)
    assert len(res.sound_flags(row)) == len(res.sound(row)[1])
    (line,) = [m for m in said if "sound health" in m]
    assert f"{chunks.sum()} of {rec['samples']} audio chunks clipped" in line
    overall = res.meta["sound_health"]
    assert overall["clipped"] == rec["clipped"] and overall["notable_logs"] == [0]


def test_one_by_one_handlers_flag_the_same_chunks(loud_log, tmp_path, monkeypatch):
    """The bulk decoder's vectorised count and the per-message one agree, byte for byte."""
    from robust_irl_cli.logs import chunk_read

    cfg, log = loud_log
    a = ingest_logs([log], cfg, Cache(tmp_path / "a"))

    def handlers_of(self, cid):  # every channel's messages one at a time
        return [c for c in np.unique(cid).tolist() if self.handlers.get(c) is not None], []

    monkeypatch.setattr(chunk_read.ChunkRecords, "_handlers_of", handlers_of)
    b = ingest_logs([log], cfg, Cache(tmp_path / "b"))
    for name in ("samples.npz", "meta.json", "epochs.csv"):
        if name == "meta.json":
            ja, jb = (json.loads((p / name).read_text()) for p in (a, b))
            for j in (ja, jb):
                for s in j["sources"]:
                    s.pop("path")
            assert ja == jb
        else:
            assert (a / name).read_bytes() == (b / name).read_bytes()


# -- raw audio: ros-drivers' AudioData bytes (S16LE) -------------------------------------------


def test_ros_drivers_pcm_clipped_and_silent_chunks(tmp_path):
    rng = np.random.default_rng(5)
    msgs = [("/rirl/audio_info", ros2.AUDIO_INFO, T0,
             ros2.encode_audio_info(1, 16000, "S16LE", 256000, "wave"))]
    pcm = rng.integers(-3000, 3000, size=(300, 512)).astype("<i2")
    pcm[10, 5], pcm[11, 0], pcm[11, 1], pcm[12, 7] = 32767, -32768, -32767, 32766
    pcm[20:25] = 0
    for j in range(300):
        t = T0 + (j + 1) * 32_000_000
        msgs.append(("/rirl/audio", ros2.AUDIO_DATA, t, ros2.encode_audio_data(pcm[j].tobytes())))
    log = write_custom(tmp_path / "raw.mcap", msgs)
    cfg = load_config(CORRIDOR_YAML, ["ingest.start_time=1700000000", "ingest.min_samples=8",
                                      "ingest.check_clock=false"])
    res = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c")))
    rec = res.meta["sources"][0]["sound_health"]
    assert res.meta["sources"][0]["audio_flavour"] == "raw"
    assert rec["clipped"] == 2 and rec["full_scale_pcm_samples"] == 3  # 32766 is not on the rail
    assert rec["silent_chunks"] == 5 and rec["non_positive"] == 5 and rec["noise_law"] == "power"
    # chunks are in time order here: flag k is chunk k's
    want = np.zeros(300, np.uint8)
    want[[10, 11]] = CLIPPED
    want[20:25] = SILENT | NON_POSITIVE
    assert np.array_equal(res.sound_flag_bits, want)


# -- Float32 intensity ---------------------------------------------------------------------------
def _copy_adding(src, dst, floor: float) -> None:
    """``src`` with ``floor`` added to every Float32 sound reading."""
    with open(dst, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        ids = {}

        def on_channel(ch, schema):
            sid = w.register_schema(schema.name, schema.encoding, schema.data) if schema else 0
            ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid, dict(ch.metadata))
            sound = ch.topic == "/rirl/sound_intensity"

            def h(t, pt, payload):
                p = bytes(payload)
                if sound:
                    v = float(np.frombuffer(p, "<f4", 1, 4)[0])
                    p = ros2.encode_float32(v + floor)
                w.add_message(ids[ch.id], t, p, pt)

            return h

        rep = scan_log(src, on_channel, keep_attachments=True)
        for m in rep.metadata:
            w.add_metadata(m["name"], m["data"])
        w.finish()


def test_float32_floor_is_estimated_within_ten_percent(tmp_path):
    over = ["sound.noise_std=0", "ingest.check_clock=false"]
    cfg = load_config(PATROL_YAML, over)
    clean = tmp_path / "clean.mcap"
    write_log(cfg, 2, clean, epochs=120)
    # the floor sits above the source at its farthest (the estimate holds that too)
    floor = 0.05
    log = tmp_path / "floor.mcap"
    _copy_adding(clean, log, floor)
    said = []
    c = load_ingest(ingest_logs([clean], cfg, Cache(tmp_path / "c"))).meta["sources"][0]
    res = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c"), progress=said.append))
    fl = res.meta["sources"][0]["sound_health"]["floor"]
    assert fl["n0"] == pytest.approx(floor, rel=0.10)
    assert fl["n0"] > floor  # from above: the source at its quietest is in it
    assert fl["quiet_epochs"] == 12 and fl["samples"] == 12 * 20 and fl["quantile"] == 0.05
    assert fl["share_of_median"] == pytest.approx(fl["n0"] / fl["median_epoch_reading"])
    assert c["sound_health"]["floor"]["n0"] < 0.1 * floor
    (line,) = [m for m in said if "sound health" in m]
    assert "a floor n0 <= " in line
    assert res.meta["sources"][0]["sound_health"]["clipped"] is None  # no audio, no clipping


def test_negative_readings_are_counted_exactly(tmp_path):
    cfg = load_config(PATROL_YAML, ["sound.noise_std=0.05", "ingest.check_clock=false"])
    log = tmp_path / "n.mcap"
    write_log(cfg, 4, log, epochs=80)
    values = []

    def on_channel(ch, schema):
        if ch.topic != "/rirl/sound_intensity":
            return None
        return lambda t, pt, p: values.append(float(np.frombuffer(bytes(p), "<f4", 1, 4)[0]))

    scan_log(log, on_channel)
    truth = int(np.count_nonzero(np.asarray(values) <= 0))
    said = []
    res = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c"), progress=said.append))
    src = res.meta["sources"][0]
    rec = src["sound_health"]
    assert src["sound_samples"]["kept"] == len(values)
    assert truth > 0 and rec["non_positive"] == truth == src["sound_samples"]["non_positive_kept"]
    assert rec["non_positive_share"] == pytest.approx(truth / len(values))
    assert np.count_nonzero(res.sound_flag_bits & NON_POSITIVE) == truth
    assert np.array_equal(res.sound_flag_bits, np.where(res.sound_intensity <= 0, 4, 0))
    assert rec["noise_law"] == "additive" and rec["silent_chunks"] is None
    assert res.meta["sound_health"]["noise_law"] == "additive"
    (line,) = [m for m in said if "sound health" in m]
    assert f"{truth} of {len(values)} readings are <= 0" in line and "additive" in line


def test_entries_without_flags_load_as_clean(tmp_path):
    cfg = load_config(PATROL_YAML, ["sound.noise_std=0.05"])
    log = tmp_path / "l.mcap"
    write_log(cfg, 1, log, epochs=20)
    entry = ingest_logs([log], cfg, Cache(tmp_path / "c"))
    assert np.count_nonzero(load_ingest(entry).sound_flag_bits) > 0
    old = tmp_path / "old"
    shutil.copytree(entry, old)
    (old / "manifest.json").unlink()  # an --out copy of an entry written before the flags
    with np.load(old / "samples.npz") as z:
        arrays = {k: z[k] for k in z.files if k != "sound_flags"}
    save_npz(old / "samples.npz", **arrays)
    res = load_ingest(old)
    assert res.sound_flag_bits.shape == res.sound_intensity.shape
    assert not res.sound_flag_bits.any() and res.sound_flag_bits.dtype == np.uint8
    assert res.sound_usable(0).all() and len(res.sound_flags(0)) == len(res.sound(0)[0])
