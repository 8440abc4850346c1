"""Javad GREIS receiver logs (``.jps``): the RTK receiver's native message stream.

Framing (public GREIS Reference Guide, "Standard Message Stream"; checked against
gpsd ``drivers/driver_greis.c`` + ``gpsd/packet.c`` and RTKLIB ``src/rcv/javad.c``):

* a standard message is ``I I H H H body``: a two-character id (``0x30``-``0x7E``),
  the body length as three upper-case hexadecimal digits, then the body;
  carriage returns and line feeds between messages are separators;
* binary messages end in the 8-bit GREIS checksum: over the id, the length
  digits and the body but its last byte, ``cs = rotl2(cs) ^ byte`` from 0, then one
  more ``rotl2`` (rotate left by two bits). ``[MF]`` (``MF009JP010109F``) carries
  the same checksum as two hex digits, text messages (``[PM]`` ...) as ``@HH``;
  the replies ``[RE]``/``[ER]`` and the file id ``[JP]`` have none (accepted when
  their body is printable text);
* a message is accepted only with a standard GREIS id (decoded, or skipped on purpose),
  a length that id can have (the exact size of a fixed-size message, ``size * satellites
  + extra`` of a per-satellite one, a bounded range otherwise) and a check that passes;
  the bytes of an NMEA sentence (``$...*hh``) are text, never a message: a receiver that
  logs both on one port interleaves them. A checked message with another id or length
  between two accepted ones is counted and skipped;
* a message that fails its check, and bytes that belong to no message, are skipped;
  reading re-synchronises on the next message that passes (counted in the report).

Decoded messages (little-endian by default; ``[MF]`` order ``1`` = big-endian;
layouts as in the guide):

=========  ===========================================================================
``[~~]``   receiver time: u4 tod (ms of day, receiver time scale); starts an epoch
``[::]``   epoch time: u4 tod (ms), ends the epoch (must equal the epoch's ``[~~]``)
``[RD]``   receiver date: u2 year, u1 month, u1 day, u1 base (0 GPS, 1 UTC(USNO),
           2 GLONASS, 3 UTC(SU), 4 Galileo)
``[GT]``   GPS time: u4 tow (ms), u2 week (modulo 1024 in old firmware: resolved
           with ``[RD]``, else with today's date)
``[UO]``   GPS-UTC: f8 a0, f4 a1, u4 tot, u2 wnt, i1 dtls, u1 dn, u2 wnlsf, i1 dtlsf
``[PV]``   f8 x, y, z (ECEF m), f4 pSigma (SEP m), f4 vx, vy, vz, vSigma, u1 solType
``[PG]``   f8 lat, lon (rad; values beyond pi/2, pi are read as degrees), alt (m, ellipsoid),
           f4 pSigma, u1 solType
``[SG]``   f4 hpos, vpos (RMS m), hvel, vvel, u1 solType
``[DP]``   f4 hdop, vdop, tdop, u1 solType (f4 edop in current firmware)
``[SI]``   satellite indices (one byte each): the number of satellites tracked
=========  ===========================================================================

A fix is an epoch (``[~~]`` ... ``[::]``) with a ``[PV]`` (else ``[PG]``) whose
solution type is not 0. Time: the epoch's ``[GT]`` (GPS time) minus the leap
seconds of ``[UO]`` (the project's leap table when the log has none, said in the
time source); epochs without ``[GT]`` are timed by ``[~~]`` on the nearest ``[GT]``'s
day (or the ``[RD]`` date). Position: ``[PV]`` ECEF to WGS84 with pymap3d (``[PG]``
only when there is no ``[PV]``). Solution types: 0 none, 1 stand-alone (single),
2 code differential (dgps), 3 RTK float, 4 RTK fixed, 5 SBAS differential (dgps);
the raw code is kept. Sigmas (1-sigma, m): ``[SG]`` (east = north = hpos/sqrt 2,
up = vpos), else ``[PV]`` pSigma/1.5382 on each axis (SEP of an isotropic normal).
Time jumps (backwards, or gaps over 10 periods), ``[JP]`` headers inside the log
(restarted logging) and ``[RE]`` replies are reported as discontinuities; fixes on
both sides are kept. One fix per epoch, as the NMEA and ``.pos`` readers hold it: an
epoch written twice with identical values is dropped (a warning), two different fixes
at one time are an error naming both byte offsets.

Everything is column-wise: checksums of every candidate header from four prefix-XOR
tables, fields gathered with structured dtypes; Python runs only over the chain of
message starts when the stream is damaged, and over the damaged gaps.
:func:`morpinet_data.synth.greis.write_greis` is the matching writer.

Modules: :mod:`.messages` (ids, layouts, lengths, checksum), :mod:`.framing`,
:mod:`.text` (interleaved NMEA), :mod:`.gaps` (accounting between messages),
:mod:`.epochs`, :mod:`.timing`, :mod:`.reader`.
"""

from __future__ import annotations

from morpinet_data.ingest.rtk.greis.messages import GREIS_QUALITY, greis_checksum
from morpinet_data.ingest.rtk.greis.reader import looks_like_greis, read_greis
from morpinet_data.ingest.rtk.greis.report import GreisIngestReport

__all__ = [
    "GREIS_QUALITY",
    "GreisIngestReport",
    "greis_checksum",
    "looks_like_greis",
    "read_greis",
]
