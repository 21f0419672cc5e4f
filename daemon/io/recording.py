"""Reading a foveate MCAP recording back (for ``foveate replay`` and ``foveate report``).

The file is read front to back with ``mcap``'s ``StreamReader`` (what its
``NonSeekingReader`` is built on), which needs no footer: a recording whose writer
was killed is read up to its last complete chunk (and :attr:`Recording.truncated` says
so). A file that is not MCAP, an MCAP file that is not a
foveate recording, or one without a configuration or ticks raises
:class:`RecordingError` naming the file.

:func:`read_run` reads the files of one rotated recording (``run.mcap``, ``run.001.mcap``,
…, in any order) as one run: their messages joined in time order, the first file's
configuration and state as the start, the later files' heads (the configuration and state
repeated at each rotation) kept but not treated as changes.
"""

from __future__ import annotations

import base64
import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from foveate.control.errors import FoveateError
from foveate.daemon.io.recorder import Topic

log = logging.getLogger(__name__)


class RecordingError(FoveateError, ValueError):
    """A file that cannot be used as a foveate recording; the message names it."""


@dataclass
class Recording:
    """The decoded messages of one recording file, in file order."""

    path: Path
    ticks: list[dict[str, Any]] = field(default_factory=list)
    detections: list[dict[str, Any]] = field(default_factory=list)
    configs: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    states: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    events: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    commands: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    statuses: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    frames: list[tuple[float, str, bytes]] = field(default_factory=list)  # (t_capture, id, jpeg)
    #: The configurations that a ``reload`` put into effect mid-run, ``(t_s, config)``.
    reloads: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    #: The files read, in time order (one, unless read with :func:`read_run`).
    files: list[Path] = field(default_factory=list)
    truncated: bool = False
    truncation: str | None = None

    @property
    def config(self) -> dict[str, Any]:
        """The configuration in effect at the start of the file."""
        return self.configs[0][1]

    @property
    def duration_s(self) -> float:
        if len(self.ticks) < 2:
            return 0.0
        return float(self.ticks[-1]["t_s"] - self.ticks[0]["t_s"])

    def frame_image(self, i: int) -> np.ndarray:
        """Frame ``i`` decoded (BGR)."""
        import cv2

        img = cv2.imdecode(np.frombuffer(self.frames[i][2], np.uint8), cv2.IMREAD_COLOR)
        if img is None:
            raise RecordingError(f"{self.path}: frame {self.frames[i][1]} is not a valid JPEG")
        return img


def read(path: str | Path, *, frames: bool = False) -> Recording:
    """Read ``path`` (see the module docstring); ``frames`` also loads the JPEG frames."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Header, Message
    from mcap.stream_reader import StreamReader

    p = Path(path)
    try:
        stream = open(p, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise RecordingError(f"{p}: cannot open: {exc.strerror}") from exc
    rec = Recording(p, files=[p])
    with stream:
        magic = stream.read(8)
        if magic[:5] != b"\x89MCAP":
            raise RecordingError(f"{p}: not an MCAP file")
        stream.seek(0)
        channels: dict[int, str] = {}
        try:
            for record in StreamReader(stream, skip_magic=False, validate_crcs=True).records:
                if isinstance(record, Header):
                    if record.profile != "foveate":
                        raise RecordingError(
                            f"{p}: an MCAP file, but not a foveate recording (profile "
                            f"{record.profile!r}, library {record.library!r})"
                        )
                elif isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = channels.get(record.channel_id)
                    if topic is not None:
                        _decode(rec, topic, record, frames)
        except RecordingError:
            raise
        except (McapError, EOFError, ValueError, KeyError, OSError) as exc:
            rec.truncated = True
            rec.truncation = f"{type(exc).__name__}: {exc}"
            log.warning("%s: read up to a damaged or missing end (%s)", p, rec.truncation)
        except Exception as exc:  # noqa: BLE001 - the mcap reader's errors vary by damage
            rec.truncated = True
            rec.truncation = f"{type(exc).__name__}: {exc}"
            log.warning("%s: read up to a damaged or missing end (%s)", p, rec.truncation)
    if not rec.configs or not rec.ticks:
        what = "is truncated before" if rec.truncated else "has no"
        raise RecordingError(
            f"{p}: {what} a configuration and ticks ({Topic.CONFIG.value}, "
            f"{Topic.TICK.value}); not a usable foveate recording"
        )
    return rec


#: Sections that must agree between the files of one run (what a reload cannot change).
_RIG_SECTIONS = ("rig", "axes", "camera", "bus", "loop")
#: Between one file's last tick and the next file's first, a gap longer than this many
#: times the longest gap between ticks inside either file (and than ``MIN_FILE_GAP_S``)
#: means a file of the run is missing.
FILE_GAP_FACTOR = 2.0
MIN_FILE_GAP_S = 0.1


def _longest_tick_gap_s(rec: Recording) -> float:
    t = np.array([float(x["t_s"]) for x in rec.ticks])
    return float(np.max(np.diff(t))) if len(t) > 1 else 0.0


def read_run(paths: Sequence[str | Path], *, frames: bool = False) -> Recording:
    """The files of one rotated recording read as one run (see the module docstring).

    Raises :class:`RecordingError` naming the files when they are not one run: another
    rig, overlapping times, a gap (a missing file), or a truncated file that is not the
    last one.
    """
    if not paths:
        raise RecordingError("no recording files given")
    recs = sorted((read(p, frames=frames) for p in paths), key=lambda r: r.ticks[0]["t_s"])
    if len(recs) == 1:
        return recs[0]
    first = recs[0]
    out = Recording(first.path, files=[r.path for r in recs])
    for prev, nxt in zip(recs, recs[1:], strict=False):
        for section in _RIG_SECTIONS:
            if prev.config.get(section) != nxt.config.get(section):
                raise RecordingError(
                    f"{nxt.path}: not the same run as {prev.path} (its [{section}] differs)"
                )
        t_end, t_next = float(prev.ticks[-1]["t_s"]), float(nxt.ticks[0]["t_s"])
        if t_next <= t_end:
            raise RecordingError(
                f"{nxt.path} starts at t = {t_next:.3f} s, before {prev.path} ends "
                f"(t = {t_end:.3f} s): not consecutive files of one run"
            )
        limit_s = max(
            MIN_FILE_GAP_S,
            FILE_GAP_FACTOR * max(_longest_tick_gap_s(prev), _longest_tick_gap_s(nxt)),
        )
        if t_next - t_end > limit_s:
            raise RecordingError(
                f"{prev.path} ends at t = {t_end:.3f} s and {nxt.path} starts at "
                f"t = {t_next:.3f} s: a file of the run is missing in between"
            )
        if prev.truncated:
            raise RecordingError(
                f"{prev.path} is truncated ({prev.truncation}) but is not the last file"
            )
    for r in recs:
        for name in ("ticks", "detections", "configs", "states", "events", "commands",
                     "statuses", "frames", "reloads"):  # fmt: skip
            getattr(out, name).extend(getattr(r, name))
    out.truncated, out.truncation = recs[-1].truncated, recs[-1].truncation
    return out


def _decode(rec: Recording, topic: str, message: Any, frames: bool) -> None:
    t = message.log_time / 1e9
    if topic == Topic.CAMERA.value:
        if frames:
            msg = json.loads(message.data)
            ts = msg["timestamp"]
            t_cap = ts["sec"] + ts["nsec"] / 1e9
            rec.frames.append((t_cap, str(msg["frame_id"]), base64.b64decode(msg["data"])))
        return
    msg = json.loads(message.data)
    if topic == Topic.TICK.value:
        rec.ticks.append(msg)
    elif topic == Topic.DETECTION.value:
        rec.detections.append(msg)
    elif topic == Topic.CONFIG.value:
        rec.configs.append((t, msg["config"]))
        if msg.get("reason") == "reload":
            rec.reloads.append((t, msg["config"]))
    elif topic == Topic.STATE.value:
        rec.states.append((t, msg))
    elif topic == Topic.EVENT.value:
        rec.events.append((t, msg))
    elif topic == Topic.COMMAND.value:
        rec.commands.append((t, msg))
    elif topic == Topic.STATUS.value:
        rec.statuses.append((t, msg))
