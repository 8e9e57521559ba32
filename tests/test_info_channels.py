"""``rirl info`` names the channels a role could read under another topic (issue 28, item
1): a sound-level node's Float32 and an audio_common_msgs stream are not "no usable sound
topic" just because they are not on the default names."""

from __future__ import annotations

import json
import subprocess

from paths import RIRL, ROOT

LOG = ROOT / "tests" / "data" / "roomsim" / "hallway-s1-intensity.mcap"


def _info(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*RIRL, "info", str(LOG), *args], capture_output=True, text=True)


def test_a_sound_topic_under_another_name_is_named_with_its_set():
    proc = _info()
    assert proc.returncode == 0, proc.stderr
    assert "could be used: --set topics.sound=/sound_level" in proc.stdout
    assert "under these topic names" in proc.stdout
    d = json.loads(_info("--json").stdout)
    assert {"role": "sound", "topic": "/sound_level", "type": "std_msgs/msg/Float32",
            "messages": 7200} in d["rirl"]["other_channels"]
    assert not d["rirl"]["would_ingest"]


def test_with_the_log_s_config_nothing_is_suggested_for_sound():
    proc = _info("-c", str(LOG.with_suffix(".yaml")))
    assert proc.returncode == 0, proc.stderr
    assert "topics.sound=" not in proc.stdout
    assert "ingest        possible" in proc.stdout
