"""ROS 2 bags in: a rosbag2 recording -> the raw contract's IMU exports and RTK fixes.

``read_bag`` gives what ``ingest`` needs to write the same raw MCAP as the CSV path
(the raw MCAP), so ``sync``, ``windows``, ``train``, ``evaluate`` and
``navigate`` run unchanged on a bag:

* **IMUs**: every ``sensor_msgs/msg/Imu`` topic (or those named, ``id -> topic``); ids
  from the topic's last number when each has its own (``/imu/4/data`` -> ``4``), else
  1, 2, ... in topic order.
* **GNSS**: the one ``sensor_msgs/msg/NavSatFix`` topic, else the one
  ``nmea_msgs/msg/Sentence`` topic (read by the project's NMEA reader,
  ``ingest/rtk/nmea.py``), or the one named.

Time: the **sample time is ``header.stamp``** (when the driver says the sample was
taken; the log time is when the recorder received it, later by the transport's
latency and its jitter). The log minus header spread (min, median, max) of every topic
is in the ingest report. Header stamps must increase (else: out of order, an error
naming the message) and keep a steady offset to the log time: a change of over 1 s
from one message to the next is a jump (the stamps leap, the recorder's clock does
not), an error naming the message; a gap (both leap: the recorder lost that time) is
not (see :mod:`.resample`). Values beyond any IMU's range (:data:`.checks.MAX_ACCEL_MPS2`,
:data:`.checks.MAX_GYRO_RPS`), fixes off the globe, a non-unit orientation and a
``nanosec`` of 1e9 or more are damaged messages (rosbag2 storage has no checksums).
NMEA sentences carry their own UTC (GGA time of day on the RMC/ZDA date;
the date of the first header stamp for GGA-only logs, unless given).

Frames: see :mod:`.mount` (REP-103 FLU by default, ``--mount`` per IMU); the raw MCAP
stores the DOT sensor frame, which ``sync`` turns into the body frame (x forward,
y right, z down). Units: the raw contract's accel m/s^2 and gyro deg/s (``rad2deg`` of
the message's rad/s). Orientation (``quat_w .. quat_z`` of the sensor frame in the
message's reference frame) is kept where given: ``orientation_covariance[0] == -1``
(REP-145) or an all-zero quaternion means none.

Rates: :mod:`.resample` (120 Hz passes through bit for bit; other rates resampled;
GNSS onto the 10 Hz grid, interpolated epochs listed in the report so ``windows`` flags
their windows). NavSatFix status -1 (no fix) and -2 (unknown) are dropped and counted;
0 (unaugmented) -> single, 1 (SBAS) -> dgps, 2 (GBAS: ground-based augmentation, what
RTK drivers report for a carrier-phase solution) -> fixed. The message's ENU covariance
and its type carry over to ``/rtk/fix`` (``foxglove.LocationFix``); NavSatFix has no
satellite count (0) nor HDOP (null).

Modules: :mod:`.reader` (:func:`read_bag`), :mod:`.topics` (which topics), :mod:`.imu`
and :mod:`.gnss` (a topic -> export or fixes), :mod:`.checks` (stamps and values),
:mod:`.reports`, and below them :mod:`.bag` (decoding), :mod:`.mount`, :mod:`.resample`.
"""

from __future__ import annotations

from morpinet_data.ingest.ros2.bag import INSTALL_HINT, require_rosbags
from morpinet_data.ingest.ros2.mount import Mount, parse_mount
from morpinet_data.ingest.ros2.reader import read_bag
from morpinet_data.ingest.ros2.reports import BagImuReport, BagRecording, BagRtkReport

__all__ = [
    "INSTALL_HINT",
    "BagImuReport",
    "BagRecording",
    "BagRtkReport",
    "Mount",
    "parse_mount",
    "read_bag",
    "require_rosbags",
]
