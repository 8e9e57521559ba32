"""Frames (issue 13, item 1): sightings and scans carried into the map frame by the log's
/tf_static or the config's poses, refused when nothing static places them, and the warnings
for empty frames, far stamps and sightings off the map or out of view."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer
from paths import PATROL_YAML
from typer.testing import CliRunner

from robust_irl_cli.cli import app
from robust_irl_cli.errors import ConfigError
from robust_irl_cli.logs import ros2
from robust_irl_cli.logs.frames import StaticTransform, resolve
from robust_irl_cli.logs.mcap_read import scan_log
from robust_irl_cli.logs.simulate import write_log
from robust_irl_cli.logs.tf import (
    batch_frame_ids,
    encode_tf_message,
    frame_id_of,
    sensor_chain,
    transforms_of,
)
from robust_irl_cli.sensors.frames import (
    Rigid,
    quaternion_from_rpy,
    quaternion_product,
    rotation_matrix,
)
from robust_irl_cli.settings import load_config
from robust_irl_cli.stages.cache import Cache
from robust_irl_cli.stages.ingest import ingest_logs, load_ingest
from robust_irl_cli.stages.learn import learn

NS = 1_000_000_000
T0 = 1_700_000_000 * NS
runner = CliRunner()


def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args], env={"COLUMNS": "200", "TERM": "dumb"})


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


# -- the transform math ---------------------------------------------------------------------

def test_a_chain_of_two_90_degree_yaws_composes_as_by_hand():
    # map <- a: at (1, 2), turned 90 deg; a <- b: at (3, 0) of a, turned 90 deg more
    a = Rigid(np.array([0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)]), [1.0, 2.0, 0.0])
    b = Rigid.from_pose(3.0, 0.0, 0.0, yaw=math.pi / 2)
    ab = a.compose(b)
    # b's origin: (1, 2) + R90 (3, 0) = (1, 5); b's x axis points along -x of the map
    x, y, yaw = ab.planar()
    assert (x, y) == pytest.approx((1.0, 5.0), abs=1e-12)
    assert abs(abs(yaw) - math.pi) < 1e-12
    assert np.allclose(ab.rotation, [0, 0, 1, 0], atol=1e-12) or np.allclose(
        ab.rotation, [0, 0, -1, 0], atol=1e-12)
    # (1, 0) of b: (3, 1) in a, (0, 5) in the map
    assert np.allclose(b.apply([[1, 0, 0]]), [[3, 1, 0]], atol=1e-12)
    assert np.allclose(ab.apply([[1, 0, 0]]), [[0, 5, 0]], atol=1e-12)
    assert np.allclose(ab.apply([[1, 0, 0]]), a.apply(b.apply([[1, 0, 0]])), atol=1e-12)
    assert ab.tilt() == pytest.approx(0.0, abs=1e-7)


def test_a_tilted_sensor_s_point_is_projected_on_the_map():
    # base_link 1 m up; the laser on it pitched 30 deg down: a return 2 m along its x axis
    base = Rigid.from_pose(0.0, 0.0, 1.0)
    q = np.array([0.0, math.sin(math.radians(15)), 0.0, math.cos(math.radians(15))])
    laser = base.compose(Rigid(q, [0.0, 0.0, 0.0]))
    p = laser.apply([[2.0, 0.0, 0.0]])[0]
    # by hand: (2 cos 30, 0, 1 - 2 sin 30) = (sqrt 3, 0, 0): on the floor
    assert p == pytest.approx([math.sqrt(3.0), 0.0, 0.0], abs=1e-12)
    assert math.degrees(laser.tilt()) == pytest.approx(30.0)
    x, y, yaw = laser.planar()
    assert (x, y, yaw) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    # the same tilt from roll-pitch-yaw, and a yaw on top: the point turns with it
    turned = Rigid.from_pose(0.0, 0.0, 1.0, pitch=math.radians(30), yaw=math.radians(90))
    assert turned.apply([[2.0, 0.0, 0.0]])[0] == pytest.approx([0.0, math.sqrt(3.0), 0.0],
                                                               abs=1e-12)


def test_quaternions_agree_with_rotation_matrices():
    rng = np.random.default_rng(0)
    for _ in range(20):
        r, p, y = rng.uniform(-math.pi, math.pi, 3)
        q = quaternion_from_rpy(r, p, y)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        assert np.allclose(rotation_matrix(q), _rz(y) @ _ry(p) @ _rx(r), atol=1e-12)
        q2 = quaternion_from_rpy(*rng.uniform(-math.pi, math.pi, 3))
        assert np.allclose(rotation_matrix(quaternion_product(q, q2)),
                           rotation_matrix(q) @ rotation_matrix(q2), atol=1e-12)
        t = Rigid(q, rng.normal(size=3))
        ident = t.compose(t.inverse())
        assert np.allclose(ident.translation, 0, atol=1e-12)
        assert np.allclose(ident.matrix(), np.eye(3), atol=1e-12)


def test_a_rigid_transform_validates_itself():
    with pytest.raises(ValueError, match="zero"):
        Rigid(np.zeros(4), np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        Rigid(np.array([0, 0, 0, 1.0]), [np.nan, 0, 0])
    with pytest.raises(ValueError, match=r"\(4,\)"):
        Rigid(np.array([0, 0, 1.0]), [0, 0, 0])
    t = Rigid(np.array([0, 0, 0, 2.0]), [0, 0, 0])
    assert np.array_equal(t.rotation, [0, 0, 0, 1]) and t.norm_error == pytest.approx(1.0)


# -- TFMessage and frame ids on the wire ----------------------------------------------------

def _theirs(type_name: str):
    schema = Schema(id=1, name=type_name, encoding="ros2msg",
                    data=ros2.DEFINITIONS[type_name].encode())
    return DecoderFactory().decoder_for("cdr", schema)


def test_tf_messages_round_trip_through_mcap_ros2():
    tfs = [(T0 + 5, "map", "base_link", Rigid.from_pose(1.0, 2.0, 0.0, yaw=0.3)),
           (T0, "base_link", "a_much_longer_frame_name", Rigid.from_pose(0.1, 0.0, 0.4, 0.1))]
    data = encode_tf_message(tfs)
    theirs = _theirs(ros2.TF_MESSAGE)(data)
    assert [(t.header.frame_id, t.child_frame_id) for t in theirs.transforms] == [
        ("map", "base_link"), ("base_link", "a_much_longer_frame_name")]
    assert theirs.transforms[1].transform.translation.z == 0.4
    mine = ros2.MessageType.from_definition(ros2.TF_MESSAGE, ros2.DEFINITIONS[ros2.TF_MESSAGE])
    back = transforms_of(mine.decode(data))
    for (stamp, parent, child, rigid), (p2, c2, s2, r2) in zip(tfs, back):
        assert (parent, child, stamp) == (p2, c2, s2)
        assert np.array_equal(rigid.rotation, r2.rotation)
        assert np.array_equal(rigid.translation, r2.translation)


def test_frame_ids_read_from_payloads_one_by_one_and_in_bulk():
    from robust_irl_cli.logs import bulk

    frames = ["", "laser", "base_laser", "laser", "", "lidar_x", "base_laser"]
    payloads = [ros2.encode_laser_scan(T0 + i, f, -1.0, 1.0, 0.5, 0, 0.1, 0.05, 5.0,
                                       np.ones(5, np.float32)) for i, f in enumerate(frames)]
    assert [frame_id_of(p) for p in payloads] == frames
    data = b"\x07" + b"".join(payloads)
    sizes = np.array([len(p) for p in payloads])
    end = 1 + np.cumsum(sizes)
    t = np.arange(len(payloads), dtype=np.int64)
    b = bulk.Batch(data, np.frombuffer(data, np.uint8), t, t, end - sizes, end)
    ok = bulk.laser_scans(b).ok
    ok[2] = False
    names, index = batch_frame_ids(b, ok)
    assert index[2] == -1
    assert [names[i] for i in index[ok]] == [f for f, k in zip(frames, ok) if k]
    with pytest.raises(ros2.DecodeError):
        frame_id_of(payloads[1][:18])


# -- resolving a frame ----------------------------------------------------------------------

def _static(**links):
    return {child: StaticTransform(parent, rigid) for child, (parent, rigid) in links.items()}


def test_the_log_s_chain_first_then_the_config_s_poses():
    log = _static(base_laser=("base_link", Rigid.from_pose(0.5, 0.0, 0.3)),
                  base_link=("map", Rigid.from_pose(2.0, 1.0, 0.0, yaw=math.pi / 2)))
    cfg = load_config(PATROL_YAML, ["frames.static.base_laser.x=9"])
    placement, _ = resolve("base_laser", log, cfg)
    assert placement.chain == ("map", "base_link", "base_laser")
    assert placement.via == ("/tf_static", "/tf_static")  # the log's chain wins
    assert placement.transform.planar()[:2] == pytest.approx((2.0, 1.5))
    # base_link not placed by the log: the config places it, the log's link below is kept
    del log["base_link"]
    assert resolve("base_laser", log, cfg)[0] is not None  # frames.static.base_laser (x 9)
    assert resolve("base_laser", log, cfg)[0].transform.planar()[0] == pytest.approx(9.0)
    cfg = load_config(PATROL_YAML, ["frames.static.base_link.x=4", "frames.static.base_link.y=1"])
    placement, _ = resolve("base_laser", log, cfg)
    assert placement.via == ("config", "/tf_static")
    assert placement.transform.planar()[:2] == pytest.approx((4.5, 1.0))
    # neither: the static chain's end is named
    assert resolve("base_laser", log, load_config(PATROL_YAML)) == (None, "base_link")


def test_config_poses_validate_themselves():
    with pytest.raises(ConfigError, match="loop"):
        load_config(PATROL_YAML, ["frames.static.a.parent=b", "frames.static.b.parent=a"])
    with pytest.raises(ConfigError, match="frames.static.map: is the map frame"):
        load_config(PATROL_YAML, ["frames.static.map.x=1"])
    with pytest.raises(ConfigError, match="frames.static.laser.yaw: unknown key"):
        load_config(PATROL_YAML, ["frames.static.laser.yaw=1"])
    with pytest.raises(ConfigError, match="frames.view_margin: must be >= 0"):
        load_config(PATROL_YAML, ["frames.view_margin=-1"])


# -- the simulator in sensor frames, end to end ---------------------------------------------

@pytest.mark.parametrize("laser", [False, True], ids=["sightings", "laserscan"])
def test_sensor_frame_logs_learn_what_map_frame_logs_learn(tmp_path, laser):
    over = ["range.laser_scan=true"] if laser else []
    results = []
    for sensor_frames in (False, True):
        cfg = load_config(PATROL_YAML, over + [f"simulate.sensor_frames={sensor_frames}"])
        log = tmp_path / f"s{int(sensor_frames)}.mcap"
        write_log(cfg, 7, log, epochs=80)
        ing = load_ingest(ingest_logs([log], cfg, Cache(tmp_path / "c")))
        [(res, _, _)] = learn(log, cfg, ["robust"], Cache(tmp_path / "c"))
        results.append((log, ing, res))
    (log0, a, ra), (log1, b, rb) = results
    assert a.path != b.path
    frames = b.meta["sources"][0]["frames"]["frames"]
    assert list(frames) == ["base_laser"]
    assert frames["base_laser"]["placed_by"] == "map -> base_link -> base_laser (/tf_static)"
    assert frames["base_laser"]["pose"][2] == pytest.approx(0.35)
    assert list(a.meta["sources"][0]["frames"]["frames"]) == ["map"]
    assert len(a.range_xy) > 30 and a.range_xy.shape == b.range_xy.shape
    np.testing.assert_allclose(b.range_xy, a.range_xy, rtol=0, atol=1e-9)
    assert np.array_equal(a.range_tau, b.range_tau) and np.array_equal(a.range_offsets,
                                                                      b.range_offsets)
    assert ra["theta"].keys() == rb["theta"].keys()
    for k in ra["theta"]:
        assert rb["theta"][k] == pytest.approx(ra["theta"][k], rel=1e-6, abs=1e-9), k
    # the sensor-frame log really is in the sensor's frame, with its /tf_static
    rep = scan_log(log1, keep_attachments=True)
    topics = {c.topic for c in rep.channels.values()}
    assert "/tf_static" in topics and "/tf_static" not in {c.topic for c in
                                                          scan_log(log0).channels.values()}


def test_the_simulated_chain_puts_the_sensor_at_the_listener(tmp_path):
    from robust_irl_cli.domains import build_domain

    cfg = load_config(PATROL_YAML, ["simulate.sensor_frames=true", "range.scan_yaw_deg=30",
                                    "simulate.sensor_mount=[0.3, -0.2, 0.5, 75]"])
    base, mount = sensor_chain(cfg, build_domain(cfg.domain))
    x, y, yaw = base.compose(mount).planar()
    assert (x, y) == pytest.approx((14.5, 1.5)) and math.degrees(yaw) == pytest.approx(30.0)
    assert base.translation[2] == 0.0 and base.compose(mount).translation[2] == 0.5
    # a map-frame log leaves the frame keys out of its config.yaml (the bundled logs' bytes)
    log = tmp_path / "m.mcap"
    write_log(load_config(PATROL_YAML), 1, log, epochs=3)
    import yaml

    att = yaml.safe_load(scan_log(log, keep_attachments=True).attachments[0]["data"])
    assert "sensor_frames" not in att["simulate"] and "tf_static" not in att["topics"]


# -- tiny logs of a user's own: refusals and warnings through the CLI -----------------------

POINT_DEF = ros2.DEFINITIONS[ros2.POINT_STAMPED]
TF_DEF = ros2.DEFINITIONS[ros2.TF_MESSAGE]
# map points of the default patrol map (listener at (14.5, 1.5)): a cell in view, a hallway
# cell out of view, an inner wall, and far off the map
IN_VIEW, OUT_OF_VIEW, ON_WALL, OFF_MAP = (12.5, 1.5), (3.5, 1.5), (5.5, 3.5), (-20.0, 40.0)


def _tf(parent, child, x=0.0, y=0.0, z=0.0, yaw_deg=0.0):
    q = quaternion_from_rpy(0.0, 0.0, math.radians(yaw_deg))
    return {"header": {"stamp": {"sec": T0 // NS, "nanosec": 0}, "frame_id": parent},
            "child_frame_id": child,
            "transform": {"translation": {"x": x, "y": y, "z": z},
                          "rotation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}}}


def _point(frame, xyz, stamp_ns):
    sec, nsec = divmod(stamp_ns, NS)
    return {"header": {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": frame},
            "point": dict(zip("xyz", xyz))}


def _tiny_log(path, sightings, tf_static=(), tf=(), epochs=6):
    """A log as a user's script writes it: Float32 sound at 20 Hz, PointStamped sightings
    ``(log time, frame, (x, y, z), stamp)``, TFMessages (lists of transforms) on /tf_static
    (the first at the start, the others later) and /tf."""
    with open(path, "wb") as fh:
        w = Ros2Writer(fh)
        f32 = w.register_msgdef("std_msgs/msg/Float32", "float32 data\n")
        pt = w.register_msgdef(ros2.POINT_STAMPED, POINT_DEF)
        tfd = w.register_msgdef(ros2.TF_MESSAGE, TF_DEF)
        msgs = [(T0 + i * NS // 20, "/rirl/sound_intensity", f32,
                 {"data": 0.05 + 0.01 * math.sin(i / 7)}) for i in range(epochs * 40)]
        msgs += [(t, "/rirl/range_sighting", pt, _point(f, xyz, s)) for t, f, xyz, s in sightings]
        msgs += [(T0 + k * 3 * NS, "/tf_static", tfd, {"transforms": list(m)})
                 for k, m in enumerate(tf_static)]
        msgs += [(T0 + k * NS // 10, "/tf", tfd, {"transforms": list(m)}) for k, m in enumerate(tf)]
        for seq, (t, topic, schema, msg) in enumerate(sorted(msgs, key=lambda m: m[0])):
            w.write_message(topic, schema, msg, log_time=t, publish_time=t, sequence=seq)
        w.finish()
    return path


def _laser_xyz(p, at=(14.5, 1.5), yaw_deg=180.0, z=0.3):
    """A map point on the floor as a laser at ``at`` (height ``z``) facing ``yaw_deg`` sees it."""
    a = math.radians(yaw_deg)
    dx, dy = p[0] - at[0], p[1] - at[1]
    return (math.cos(a) * dx + math.sin(a) * dy, -math.sin(a) * dx + math.cos(a) * dy, -z)


def _sightings(frame, points, lag_ns=0, start_ns=NS // 2):
    """PointStamped sightings every 0.2 s from ``start_ns`` after the log's start, stamped
    ``lag_ns`` after their log time."""
    return [(T0 + start_ns + i * NS // 5, frame, xyz, T0 + start_ns + i * NS // 5 + lag_ns)
            for i, xyz in enumerate(points)]


def _ingest(tmp_path, log, *sets):
    args = ["ingest", log, "--config", PATROL_YAML, "--cache-dir", tmp_path / "c",
            "--set", "ingest.start_time=1700000000"]
    for s in sets:
        args += ["--set", s]
    return _invoke(*args)


def _one_error_line(res) -> str:
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rirl: error: "), res.stderr
    assert "Traceback" not in res.output
    return lines[0]


def test_an_unknown_frame_is_refused_naming_both_fixes(tmp_path):
    log = _tiny_log(tmp_path / "u.mcap", _sightings("base_laser", [_laser_xyz(IN_VIEW)] * 5))
    line = _one_error_line(_ingest(tmp_path, log))
    assert "/rirl/range_sighting are in frame 'base_laser'" in line
    assert "the log has no transforms on /tf_static" in line
    assert "no static transform places in the map frame 'map'" in line
    assert "publish the sensor's static transform on /tf_static" in line
    assert "frames.static: {base_laser: {parent: map, x: ..." in line
    # a partial chain: where it ends is said
    log = _tiny_log(tmp_path / "p.mcap", _sightings("base_laser", [_laser_xyz(IN_VIEW)] * 5),
                    tf_static=[[_tf("base_link", "base_laser", z=0.3, yaw_deg=180)]])
    assert "its static chain ends at 'base_link', which nothing places in 'map'" in \
        _one_error_line(_ingest(tmp_path, log))
    # a ROS 1 style name: the leading slash is pointed out
    log = _tiny_log(tmp_path / "s.mcap", _sightings("/map", [(*IN_VIEW, 0.0)] * 5))
    assert "ROS 2 frame ids have no leading '/': 'map' is known" in \
        _one_error_line(_ingest(tmp_path, log))


def test_a_chain_through_the_moving_tf_is_refused(tmp_path):
    log = _tiny_log(tmp_path / "m.mcap", _sightings("laser", [_laser_xyz(IN_VIEW)] * 5),
                    tf_static=[[_tf("base_link", "laser", z=0.3, yaw_deg=180)]],
                    tf=[[_tf("map", "odom"), _tf("odom", "base_link", x=14.5, y=1.5)]] * 30)
    line = _one_error_line(_ingest(tmp_path, log))
    assert "reaches the map frame 'map' only through the moving /tf" in line
    assert "map -> odom" in line and "odom -> base_link" in line
    assert "the learner's sensor does not move" in line
    assert "frames.static: {laser: {parent: map" in line
    # the fix the message names: base_link's fixed pose in the config (the log's
    # base_link -> laser kept)
    res = _ingest(tmp_path, log, "frames.static.base_link.x=14.5", "frames.static.base_link.y=1.5")
    assert res.exit_code == 0, res.output
    ing = load_ingest(res.stdout.strip())
    assert np.allclose(ing.range_xy, [IN_VIEW] * 5, atol=1e-9)


def test_static_transforms_spread_over_several_latched_messages_are_composed(tmp_path):
    # the laser's transform comes in a later /tf_static message than the sightings
    points = [_laser_xyz(p, at=(14.5, 1.5), yaw_deg=180.0) for p in
              [IN_VIEW, (11.5, 1.5), (13.5, 2.5), (10.5, 1.5)]]
    log = _tiny_log(tmp_path / "s.mcap", _sightings("base_laser", points),
                    tf_static=[[_tf("map", "base_link", 14.5, 1.5, 0.0, 90.0)],
                               [_tf("base_link", "base_laser", 0.0, 0.0, 0.3, 90.0)]])
    res = _ingest(tmp_path, log)
    assert res.exit_code == 0, res.output
    ing = load_ingest(res.stdout.strip())
    assert np.allclose(ing.range_xy, [IN_VIEW, (11.5, 1.5), (13.5, 2.5), (10.5, 1.5)],
                       atol=1e-9)
    rec = ing.meta["sources"][0]["frames"]
    assert rec["frames"]["base_laser"]["placed_by"] == \
        "map -> base_link -> base_laser (/tf_static)"
    pose = rec["frames"]["base_laser"]["pose"]
    assert pose[:3] == pytest.approx([14.5, 1.5, 0.3]) and abs(pose[3]) == pytest.approx(180.0)
    ours = ("frame", "header.stamp", "left out", "/tf_static", "frames.static")
    assert not [ln for ln in res.stderr.splitlines() if "warning" in ln and any(
        w in ln for w in ours)], res.stderr


def test_an_empty_frame_is_the_map_frame_with_one_warning(tmp_path):
    log = _tiny_log(tmp_path / "e.mcap", _sightings("", [(*IN_VIEW, 0.0)] * 7)
                    + _sightings("map", [(*IN_VIEW, 0.0)] * 2, start_ns=3 * NS))
    res = _ingest(tmp_path, log)
    assert res.exit_code == 0, res.output
    warned = [ln for ln in res.stderr.splitlines() if "empty header.frame_id" in ln]
    assert len(warned) == 1
    assert "7 sightings on /rirl/range_sighting have an empty header.frame_id: taken as the map " \
           "frame 'map'" in warned[0]
    ing = load_ingest(res.stdout.strip())
    assert len(ing.range_xy) == 9


def test_stamps_far_from_the_log_time_are_counted_not_dropped(tmp_path):
    log = _tiny_log(tmp_path / "t.mcap", _sightings("map", [(*IN_VIEW, 0.0)] * 6)
                    + _sightings("map", [(*IN_VIEW, 0.0)] * 4, lag_ns=5 * NS // 2))
    res = _ingest(tmp_path, log)
    assert res.exit_code == 0, res.output
    assert ("4 of 10 sightings on /rirl/range_sighting have a header.stamp more than 2 s from "
            "their log time (up to 2.5 s; ingest.stamp_tolerance)") in res.stderr
    ing = load_ingest(res.stdout.strip())
    assert ing.meta["sources"][0]["frames"]["stamp_far"] == 4
    assert ing.meta["sources"][0]["range_sightings"]["received"] == 10
    res = _ingest(tmp_path, log, "ingest.stamp_tolerance=3")
    assert res.exit_code == 0 and "header.stamp more than" not in res.stderr


def test_sightings_off_the_map_on_walls_or_out_of_view_are_left_out_and_counted(tmp_path):
    points = [IN_VIEW] * 3 + [OUT_OF_VIEW] * 2 + [ON_WALL] * 4 + [OFF_MAP] + [(13.5, 3.2)]
    log = _tiny_log(tmp_path / "o.mcap", _sightings("map", [(*p, 0.0) for p in points]))
    res = _ingest(tmp_path, log)
    assert res.exit_code == 0, res.output
    assert ("sightings left out, farther than frames.view_margin (0.25 m) from every cell the "
            "range finder sees: 1 off the map, 4 on walls or cells the patroller cannot enter, "
            "2 in hallway cells out of its view (of 11 from /rirl/range_sighting)") in res.stderr
    ing = load_ingest(res.stdout.strip())
    src = ing.meta["sources"][0]
    assert src["frames"]["left_out"] == {"off_map": 1, "on_wall": 4, "out_of_view": 2}
    assert any("sightings left out" in n for n in src["notes"])
    # (13.5, 3.2): 0.2 m past the in-view cell (4, 13), within the margin: kept
    assert np.allclose(ing.range_xy, [IN_VIEW] * 3 + [(13.5, 3.2)])
    assert int(ing.epochs["n_range"].sum()) == 4
    # with no margin the one past the edge goes too (its cell, (3, 13), is out of view)
    res = _ingest(tmp_path, log, "frames.view_margin=0")
    assert res.exit_code == 0 and "3 in hallway cells out of its view" in res.stderr


def test_a_sensor_frame_scan_without_tf_static_is_refused_then_placed_by_the_config(tmp_path):
    over = ["range.laser_scan=true", "simulate.sensor_frames=true", "range.scan_yaw_deg=20"]
    cfg = load_config(PATROL_YAML, over)
    log = tmp_path / "l.mcap"
    write_log(cfg, 3, log, epochs=60)
    line = _one_error_line(_ingest(tmp_path, log, "topics.tf_static=/elsewhere"))
    assert "the scans on /scan are in frame 'base_laser'" in line
    assert "the log has no transforms on /elsewhere" in line
    # the pose /tf_static would give, from the config instead: the same sightings
    placed = ["frames.static.base_laser.x=14.5", "frames.static.base_laser.y=1.5",
              "frames.static.base_laser.z=0.35", "frames.static.base_laser.yaw_deg=20"]
    by_config = _ingest(tmp_path, log, "topics.tf_static=/elsewhere", *placed)
    by_log = _ingest(tmp_path, log)
    assert by_config.exit_code == 0 and by_log.exit_code == 0, by_config.output
    a, b = load_ingest(by_config.stdout.strip()), load_ingest(by_log.stdout.strip())
    assert len(a.range_xy) > 20
    np.testing.assert_allclose(a.range_xy, b.range_xy, rtol=0, atol=1e-9)
    assert a.meta["sources"][0]["frames"]["frames"]["base_laser"]["placed_by"] == \
        "map -> base_laser (config)"
    # a process pool gives the same artifacts
    cfg = load_config(PATROL_YAML, over)
    e1 = ingest_logs([log], cfg, Cache(tmp_path / "j1"), jobs=1)
    e2 = ingest_logs([log], cfg, Cache(tmp_path / "j2"), jobs=2)
    for name in ("epochs.csv", "samples.npz", "meta.json"):
        assert (e1 / name).read_bytes() == (e2 / name).read_bytes(), name


def test_bulk_and_one_by_one_collection_keep_the_same_frames(tmp_path, monkeypatch):
    from robust_irl_cli.domains import build_domain
    from robust_irl_cli.logs import chunk_read
    from robust_irl_cli.logs.collect import LogCollector

    over = ["range.laser_scan=true", "simulate.sensor_frames=true", "range.background_scans=40"]
    cfg = load_config(PATROL_YAML, over)
    log = tmp_path / "l.mcap"
    write_log(cfg, 2, log, epochs=40)

    def collect():
        col = LogCollector(cfg, build_domain(cfg.domain))
        scan_log(log, col.on_channel)
        col.finish()
        sf = col.frames
        return (bytes(col.scan_t), bytes(col.scan_xy), bytes(col.scan_frame),
                bytes(sf.lags["scan"]), dict(sf.messages), sf.ids.names, sorted(sf.static))

    bulk = collect()
    assert bulk[5] == ["map", "", "base_laser"] and bulk[6] == ["base_laser", "base_link"]
    assert len(bulk[2]) > 0 and set(np.frombuffer(bulk[2], np.int64).tolist()) == {2}

    def handlers_of(self, cid):
        return [c for c in np.unique(cid).tolist() if self.handlers.get(c) is not None], []

    monkeypatch.setattr(chunk_read.ChunkRecords, "_handlers_of", handlers_of)
    assert collect() == bulk


def test_a_sensor_frame_log_rewritten_by_rosbags_ingests_the_same(tmp_path):
    """/tf_static and the sensor-frame LaserScan as another writer (rosbags, with its own
    message definitions) stores them."""
    pytest.importorskip("rosbags")
    from test_logs_interop import _rewrite_with_rosbags

    over = ["topics.ground_truth=", "range.laser_scan=true", "simulate.sensor_frames=true"]
    cfg = load_config(PATROL_YAML, over + ["ingest.start_time=1700000000"])
    ours = tmp_path / "ours.mcap"
    write_log(cfg, 2, ours, epochs=50)
    theirs = _rewrite_with_rosbags(ours, tmp_path / "bag")
    a = load_ingest(ingest_logs([ours], cfg, Cache(tmp_path / "c")))
    b = load_ingest(ingest_logs([theirs], cfg, Cache(tmp_path / "c")))
    assert len(a.range_xy) > 10 and np.array_equal(a.range_xy, b.range_xy)
    assert b.meta["sources"][0]["frames"]["frames"]["base_laser"]["placed_by"] == \
        "map -> base_link -> base_laser (/tf_static)"
