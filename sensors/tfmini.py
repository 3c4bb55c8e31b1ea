"""Benewake TFMini / TFMini-S / TFMini Plus: the 9-byte UART frame, pure encode and parse.

Frame: ``59 59 DistL DistH StrL StrH b6 b7 checksum``, distance in cm (little-endian), the
checksum the low byte of the sum of the first 8 bytes. b6/b7 are the distance mode on the
original TFMini and the temperature on the S and Plus; the parser ignores them.

Invalid readings differ per model (vendor manuals; see docs/drivers.md for the table). PX4
and ArduPilot do not check the signal strength, so a TFMini Plus "0" or a TFMini-S "-2"
reaches their average; this parser gates on strength itself and says why a sample is invalid.

Limit of the protocol: a false header in garbage whose 9-byte window overlaps a real frame
passes the checksum 1 time in 256 and then hides that frame; nothing in the frame can tell
the two apart. A bad checksum never hides a frame (the search resumes one byte later).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from sensors.readings import LidarSample

HEADER = b"\x59\x59"
FRAME_LEN = 9
MIN_RANGE_CM = 30  # 0.3 m: the original TFMini's minimum, used for all models (issue spec)
STRENGTH_SATURATED = 0xFFFF


@dataclass(frozen=True)
class ModelRules:
    """How one model marks a reading as not a valid hit.

    codes: distance-field values that mean "no valid hit", each with its reason.
    min_strength: strengths below this are too weak to trust.
    max_range_cm: the largest distance that is a real measurement (the original TFMini
    clamps everything beyond 12 m to exactly 1200, so 1200 is not a measurement there).
    """

    codes: dict[int, str]
    min_strength: int
    max_range_cm: int


MODELS: dict[str, ModelRules] = {
    # Strength < 20 -> 0xFFFF; target beyond 12 m -> 1200 clamp (TFmini manual p.12).
    "tfmini": ModelRules({0xFFFF: "weak"}, min_strength=20, max_range_cm=1199),
    # Strength <= 100 -> -1; strength saturated -> -2; ambient light saturated -> -4 (table 8).
    "tfmini-s": ModelRules(
        {0xFFFF: "weak", 0xFFFE: "saturated", 0xFFFC: "ambient"},
        min_strength=101,
        max_range_cm=1200,
    ),
    # Strength < 100 or = 65535 -> distance 0 (TFmini Plus manual p.13).
    "tfmini-plus": ModelRules({0: "weak"}, min_strength=100, max_range_cm=1200),
}

REASONS = ("weak", "saturated", "ambient", "no_target", "out_of_range")


def checksum(data: bytes) -> int:
    """Low byte of the sum of the given bytes (the first 8 of a frame)."""
    return sum(data) & 0xFF


def encode_frame(distance_cm: int, strength: int, b6: int = 0, b7: int = 0) -> bytes:
    """One 9-byte frame as the sensor sends it. distance_cm and strength are uint16."""
    body = HEADER + bytes(
        (distance_cm & 0xFF, distance_cm >> 8 & 0xFF, strength & 0xFF, strength >> 8 & 0xFF, b6, b7)
    )
    return body + bytes((checksum(body),))


def classify(distance_cm: int, strength: int, rules: ModelRules) -> str:
    """The reason a reading is invalid under the model's rules, or "" when it is a valid hit."""
    if distance_cm in rules.codes:
        reason = rules.codes[distance_cm]
        # A "weak" code with a saturated or healthy strength is not explained by strength.
        if reason == "weak" and strength == STRENGTH_SATURATED:
            return "saturated"
        if reason == "weak" and strength >= rules.min_strength:
            return "no_target"
        return reason
    if strength == STRENGTH_SATURATED:
        return "saturated"
    if strength < rules.min_strength:
        return "weak"
    if not MIN_RANGE_CM <= distance_cm <= rules.max_range_cm:
        return "out_of_range"
    return ""


class TfminiParser:
    """Incremental parser for one sensor's byte stream.

    ``feed`` takes whatever bytes arrived (any split) and returns the samples of every complete
    frame, all stamped with the arrival time ``t`` (s). It resynchronises on the header after
    garbage; a candidate with a bad checksum is dropped and the search resumes one byte later,
    so a real frame that starts inside a corrupt or truncated one is still found.

    Counters: frames_ok (checksum good), frames_dropped (bad checksum), bytes_skipped (bytes
    not part of a good frame), invalid_readings (good frames per invalid reason).
    """

    def __init__(self, model: str = "tfmini", index: int = 0):
        if model not in MODELS:
            raise ValueError(f"unknown TFMini model {model!r}, expected one of {', '.join(MODELS)}")
        self.model = model
        self.index = index
        self.rules = MODELS[model]
        self.frames_ok = 0
        self.frames_dropped = 0
        self.bytes_skipped = 0
        self.invalid_readings: Counter[str] = Counter()
        self._buffer = bytearray()

    def feed(self, data: bytes, t: float) -> list[LidarSample]:
        buf = self._buffer
        buf += data
        samples = []
        pos = 0
        while True:
            start = buf.find(HEADER, pos)
            if start < 0:
                # Keep a trailing 0x59: it may be the first half of the next header.
                keep = len(buf) - 1 if buf.endswith(HEADER[:1]) else len(buf)
                self.bytes_skipped += max(keep, pos) - pos
                pos = max(keep, pos)
                break
            self.bytes_skipped += start - pos
            pos = start
            if len(buf) - start < FRAME_LEN:
                break
            frame = buf[start : start + FRAME_LEN]
            if checksum(frame[:8]) != frame[8]:
                self.frames_dropped += 1
                self.bytes_skipped += 1
                pos = start + 1
                continue
            samples.append(self._sample(frame, t))
            pos = start + FRAME_LEN
        del buf[:pos]
        return samples

    def _sample(self, frame: bytearray, t: float) -> LidarSample:
        self.frames_ok += 1
        distance_cm = frame[2] | frame[3] << 8
        strength = frame[4] | frame[5] << 8
        reason = classify(distance_cm, strength, self.rules)
        if reason:
            self.invalid_readings[reason] += 1
            return LidarSample.invalid(t, self.index, strength, reason)
        return LidarSample(t, self.index, distance_cm / 100.0, strength, True)

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a frame."""
        return len(self._buffer)
