"""Build the embedded sample in data/sample/ from the public MoRPINet dataset.

What it writes (deterministic: same inputs, same bytes):

* ``raw_imu_g_4.csv.gz``, ``raw_imu_g_5.csv.gz``: the publisher's raw DOT exports
  of trajectory g, byte for byte, gzip-compressed (level 9, no name/time stamp).
* ``rtk_g.nmea.gz``: an RTK log rebuilt from ``syncdata/rtk/ned_g.npy`` (no raw
  RTK log was ever published) with :func:`morpinet_data.synth.simulate.rebuild_rtk_track`
  and the default :class:`~morpinet_data.synth.simulate.RebuildConfig`: WGS84 origin
  (32.1133 N, 34.8044 E, 40 m), published epoch 0 at 2024-06-01T09:00:00Z,
  80 s static before and 60 s after the motion (Gaussian noise 8 mm horizontal,
  15 mm vertical, seed 7), RTK fixed throughout, GGA + RMC at 10 Hz.

Usage: ``python scripts/make_sample.py [DATA_ROOT] [OUT_DIR]``.
"""

from __future__ import annotations

import gzip
import sys
import tempfile
from pathlib import Path

import numpy as np

from morpinet_data.synth.simulate import RebuildConfig, rebuild_rtk_track


def _gzip(src: bytes, dst: Path) -> None:
    dst.write_bytes(gzip.compress(src, compresslevel=9, mtime=0))


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "../shared/datasets/morpinet-public")
    out = Path(sys.argv[2] if len(sys.argv) > 2 else "data/sample")
    out.mkdir(parents=True, exist_ok=True)
    raw = root / "dataset" / "raw_data" / "imu_csv"
    for imu in ("4", "5"):
        _gzip((raw / f"raw_imu_g_{imu}.csv").read_bytes(), out / f"raw_imu_g_{imu}.csv.gz")
    ned = np.load(root / "dataset" / "syncdata" / "rtk" / "ned_g.npy")
    track = rebuild_rtk_track(ned, RebuildConfig())
    with tempfile.TemporaryDirectory() as tmp:
        log = track.write_nmea(Path(tmp) / "rtk_g.nmea")
        _gzip(log.read_bytes(), out / "rtk_g.nmea.gz")


if __name__ == "__main__":
    main()
