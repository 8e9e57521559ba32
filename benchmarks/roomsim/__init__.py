"""Realistic test logs of the patrol from the field's own simulators (issue 26, item 5).

A patroller drives the patrol domain's true optimal policy as a differential-drive robot
(ir-sim's unicycle with velocity noise and acceleration limits, steered by a tracking
controller along a jittered reference), its motor noise is rendered at the learner's
microphone by an image-source + ray-tracing room (pyroomacoustics) of the map's shape,
with ventilation noise, and a lidar at the learner scans it. The log is written as a
robot's recorder would (raw audio, a sound level, LaserScan in a sensor frame,
/tf_static, /map; no ground truth), the truth beside it.

* :mod:`.render` the scenes, the drive, the room and the audio;
* :mod:`.write` the MCAP, the truth files and the rirl config a user would write;
* :mod:`.score` scores a rirl learn result against the truth;
* ``python -m benchmarks.roomsim --scene hallway --seed 1 --minutes 12 --out DIR``.

The simulators are optional extras (``pip install '.[roomsim]'``), not rirl dependencies.
"""
