"""Messages that name the cause (issue 25, item 6): a NaN or infinite /map origin or
/tf_static transform is refused naming the field and the topic (not "the hiding spot lies
outside the map" or "no transforms on /tf_static", and no numpy warnings); a map YAML number
written 25e-2 is 0.25 (map_server's YAML 1.2 reads it so); ``ingest.sound_source=audio`` on a
log without audio names the audio topic as the one absent."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from test_bounded_inputs import _map_log, _no_map_config
from test_frames import IN_VIEW, _ingest, _laser_xyz, _one_error_line, _sightings, _tf, _tiny_log

from robust_irl_cli.domains.occupancy import OccupancyGrid
from robust_irl_cli.errors import UserError
from robust_irl_cli.logs.mapfile import read_map_yaml
from robust_irl_cli.logs.occupancy import log_map_config


@pytest.mark.parametrize(("field", "value"), [("x", math.nan), ("y", math.inf),
                                              ("yaw", math.nan)])
def test_a_non_finite_map_origin_names_the_field_and_topic(tmp_path, field, value):
    origin = {"x": 0.0, "y": 0.0, "yaw": 0.0, field: value}
    data = np.zeros((8, 8), np.int8)
    data[0] = 100
    log = _map_log(tmp_path / "nan.mcap",
                   OccupancyGrid(data, 1.0, (origin["x"], origin["y"], origin["yaw"])))
    with _NoWarnings():
        with pytest.raises(UserError) as err:
            log_map_config(_no_map_config(1.0, (2.5, 0.5), (2.5, 2.5)), [log])
    msg = str(err.value)
    name = {"x": "info.origin.position.x", "y": "info.origin.position.y",
            "yaw": "info.origin.orientation."}[field]
    assert "/map" in msg and name in msg and "not a finite number" in msg, msg
    assert "outside the map" not in msg


class _NoWarnings:
    """Any warning inside is an error."""

    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("error")

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


@pytest.mark.parametrize(("where", "value"), [("translation", math.nan),
                                              ("rotation", math.inf)])
def test_a_non_finite_tf_static_transform_names_the_field_and_topic(tmp_path, where, value):
    bad = _tf("map", "base_laser", 14.5, 1.5, 0.3, 180.0)
    bad["transform"][where]["x"] = value
    log = _tiny_log(tmp_path / "t.mcap", _sightings("base_laser", [_laser_xyz(IN_VIEW)] * 5),
                    tf_static=[[bad]])
    line = _one_error_line(_ingest(tmp_path, log))  # one line: no numpy warnings either
    assert f"transform.{where}.x" in line and "/tf_static" in line, line
    assert "not a finite number" in line and "'base_laser'" in line, line
    assert "the log has no transforms on /tf_static" not in line


def test_a_good_transform_beside_a_bad_one_in_the_same_message_is_used(tmp_path):
    bad = _tf("map", "elsewhere", 1.0)
    bad["transform"]["translation"]["y"] = math.nan
    good = _tf("map", "base_laser", 14.5, 1.5, 0.3, 180.0)
    log = _tiny_log(tmp_path / "g.mcap", _sightings("base_laser", [_laser_xyz(IN_VIEW)] * 5),
                    tf_static=[[bad, good]])
    res = _ingest(tmp_path, log)
    assert res.exit_code == 0, res.output


@pytest.mark.parametrize(("text", "value"), [("25e-2", 0.25), ("5E-2", 0.05), ("1e0", 1.0),
                                             ("+.5", 0.5)])
def test_a_map_yaml_number_in_exponent_form_is_a_number(tmp_path, text, value):
    (tmp_path / "m.yaml").write_text(
        f"image: m.pgm\nresolution: {text}\norigin: [0.0, {text}, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    params = read_map_yaml(tmp_path / "m.yaml")
    assert params["resolution"] == value and params["origin"][1] == value
    assert isinstance(yaml.safe_load(text), str)  # what YAML 1.1 made of it


def test_a_map_yaml_word_is_still_refused_naming_the_key(tmp_path):
    from robust_irl_cli.errors import ConfigError

    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 25e\norigin: [0, 0, 0]\n"
                                     "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    with pytest.raises(ConfigError, match="resolution must be a finite number, got '25e'"):
        read_map_yaml(tmp_path / "m.yaml")


def test_sound_source_audio_on_a_log_without_audio_names_the_audio_topic(tmp_path):
    log = _tiny_log(tmp_path / "s.mcap", _sightings("map", [(*IN_VIEW, 0.0)] * 5))
    line = _one_error_line(_ingest(tmp_path, log, "ingest.sound_source=audio"))
    assert "ingest.sound_source is audio" in line, line
    assert "/rirl/audio" in line and "absent" in line, line
    # the sound topic is there: it is not called absent
    assert "/rirl/sound_intensity (std_msgs/msg/Float32) is absent" not in line, line
    assert "/rirl/sound_intensity (std_msgs/msg/Float32)" in line  # listed among what it has
