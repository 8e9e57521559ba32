"""Logs written by a third-party writer (rosbags) ingest to the same table as the simulator's;
the simulator's logs read back in rosbags and mcap-ros2-support."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from paths import PATROL_YAML

from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest

rosbags = pytest.importorskip("rosbags")
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

SENSOR_COLUMNS = ["window", "epoch", "t_start", "n_sound", "a", "b", "c", "cov_aa", "cov_ab",
                  "cov_ac", "cov_bb", "cov_bc", "cov_cc", "rmse", "n_range", "range_x", "range_y",
                  "range_tau"]


def _rewrite_with_rosbags(src, dst_dir, laser=False):
    """Copy the ROS 2 topics of ``src`` into a rosbag2 bag (MCAP storage) written by rosbags."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    with (AnyReader([src]) as reader,
          Writer(dst_dir, version=9, storage_plugin=StoragePlugin.MCAP) as writer):
        conns = {}
        for conn, t, raw in reader.messages(connections=reader.connections):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic not in conns:
                conns[conn.topic] = writer.add_connection(conn.topic, conn.msgtype, typestore=ts)
            writer.write(conns[conn.topic], t, ts.serialize_cdr(msg, conn.msgtype))
    mcaps = sorted(dst_dir.glob("*.mcap"))
    assert len(mcaps) == 1
    return mcaps[0]


@pytest.mark.parametrize("laser", [False, True], ids=["sightings", "laserscan"])
def test_rosbags_written_log_ingests_to_the_same_table(tmp_path, laser):
    over = ["topics.ground_truth=", "ingest.start_time=1700000000", "sound.noise_std=0.01"]
    if laser:
        over.append("range.laser_scan=true")
    cfg = load_config(PATROL_YAML, over)
    ours = tmp_path / "ours.mcap"
    write_log(cfg, 2, ours, epochs=60)
    theirs = _rewrite_with_rosbags(ours, tmp_path / "bag", laser)
    a = load_ingest(ingest_logs([ours], cfg, Cache(tmp_path / "c")))
    b = load_ingest(ingest_logs([theirs], cfg, Cache(tmp_path / "c")))
    assert a.path != b.path  # different bytes, different entries
    assert "rosbags" not in a.meta["sources"][0]["header"]["library"]
    pd.testing.assert_frame_equal(a.epochs[SENSOR_COLUMNS], b.epochs[SENSOR_COLUMNS])
    assert np.array_equal(a.sound_intensity, b.sound_intensity)
    assert np.array_equal(a.range_xy, b.range_xy)
    assert a.epochs["n_range"].sum() > 0
    assert b.meta["sources"][0]["range_source"] == ("scan" if laser else "sightings")


def test_simulated_log_reads_in_rosbags_and_mcap_ros2(tmp_path):
    cfg = load_config(PATROL_YAML, ["topics.ground_truth=", "sound.raw_audio=true"])
    log = tmp_path / "l.mcap"
    summary = write_log(cfg, 1, log, epochs=10)
    with AnyReader([log]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == summary["messages"]
        conn = next(c for c in reader.connections if c.topic == "/rirl/range_sighting")
        for c, t, raw in reader.messages(connections=[conn]):
            msg = reader.deserialize(raw, c.msgtype)
            assert msg.header.frame_id == "map"
            assert t == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(log, "rb") as fh:
        n = 0
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, ch, _m, dec in reader.iter_decoded_messages():
            if ch.topic == "/rirl/audio":
                pcm = np.asarray(dec.audio.audio_data.int16_data, dtype=np.float64) / 32768
                assert len(pcm) == cfg.sound.audio_chunk and np.mean(pcm * pcm) >= 0
            n += 1
        assert n == sum(summary["messages"].values())


@pytest.mark.parametrize("variant", ["lz4", "unchunked", "no_summary", "big_chunks_zstd"])
def test_writer_variants_ingest_to_the_same_table(tmp_path, variant):
    """The same messages written with other MCAP writer options (compression, chunking,
    summary and indexes) give the same table: the reader streams records in file order."""
    from mcap.writer import CompressionType, IndexType
    from mcap.writer import Writer as McapWriter

    from robust_irl_cli.logs.mcap_read import scan_log

    cfg = load_config(PATROL_YAML, ["sound.noise_std=0.01"])
    ours = tmp_path / "ours.mcap"
    write_log(cfg, 6, ours, epochs=40)
    opts = {
        "lz4": dict(compression=CompressionType.LZ4, chunk_size=2048),
        "unchunked": dict(use_chunking=False),
        "no_summary": dict(index_types=IndexType.NONE, repeat_channels=False, repeat_schemas=False,
                           use_statistics=False, use_summary_offsets=False, chunk_size=4096),
        "big_chunks_zstd": dict(chunk_size=64 * 1024 * 1024),
    }[variant]
    copy = tmp_path / f"{variant}.mcap"
    with open(copy, "wb") as fh:
        w = McapWriter(fh, **opts)
        w.start(profile="ros2", library=f"test {variant}")
        ids = {}

        def on_channel(ch, schema):
            sid = w.register_schema(schema.name, schema.encoding, schema.data)
            ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid, dict(ch.metadata))
            return lambda t, pt, payload: w.add_message(ids[ch.id], t, bytes(payload), pt)

        rep = scan_log(ours, on_channel, keep_attachments=True)
        for m in rep.metadata:
            w.add_metadata(m["name"], m["data"])
        w.finish()
    a = load_ingest(ingest_logs([ours], cfg, Cache(tmp_path / "c")))
    b = load_ingest(ingest_logs([copy], cfg, Cache(tmp_path / "c")))
    cols = SENSOR_COLUMNS + ["true_state", "true_action", "true_next_state"]
    pd.testing.assert_frame_equal(a.epochs[cols], b.epochs[cols])
    assert b.meta["true_reward"] == a.meta["true_reward"]
    assert b.meta["sources"][0]["health"]["healthy"]
