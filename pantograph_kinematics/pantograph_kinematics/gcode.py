"""G-code interpreter for the 2-axis pantograph: text -> :class:`~pantograph_kinematics.job.Job`.

Pure Python, no ROS import. Our own, small, fully tested interpreter, because the libraries
fall short: ``gcodeparser`` 0.3.0 silently drops modal lines (``X20 Y5`` after a ``G1``) and
reads ``G91.1`` as ``G91``; ``pygcode`` is GPL-3 and unmaintained since 2018. This one refuses
what it does not read instead of dropping it. Semantics follow LinuxCNC (RS274/NGC); GRBL's
list is the ceiling. Lengths in m once read (G20 inches and G21 mm at the input), angles in rad.

The subset, and nothing else (any other word or code is refused with its line and column, and
no job is returned):

* motion, modal: ``G0`` rapid, ``G1`` line, ``G2``/``G3`` clockwise / counter-clockwise arc in
  the centre form (``I``, ``J``; ``X``/``Y`` equal to the start with I/J is a full circle) or the
  radius form (``R``; R < 0 takes the arc longer than a half circle). A line with axis words and
  no motion code repeats the modal motion. An arc whose end point is not on its circle by more
  than ``arc_abs_tolerance`` (0.002 mm in G21, 0.0002 in in G20) plus ``arc_rel_tolerance`` x
  radius (1e-4) is refused; within it, the centre is moved onto the perpendicular bisector of
  the end points so that the arc passes exactly through both;
* ``G4 P`` dwell (P in s); ``G17`` (XY plane; ``G18``/``G19`` refused); ``G20``/``G21`` inch / mm;
  ``G90``/``G91`` absolute / incremental X Y Z; ``G90.1``/``G91.1`` absolute / incremental
  (default) arc centre I J; ``G61`` exact stop, ``G61.1`` exact path, ``G64`` blending (default;
  ``P`` tolerance, ``Q`` collinear-merge tolerance, in the program's unit; Q needs P);
  ``G94`` feed per minute (the only feed mode); ``F`` feed in unit/min (converted to m/s);
  ``N`` line number (first on its line); ``( )`` and ``;`` comments; a line holding only ``%``
  (a file delimiter) is skipped;
* ``M0``/``M1`` program stop / optional stop, ``M2``/``M30`` program end (the rest of the file is
  not read), ``M3``/``M5`` tool output on / off.

Z is the tool: the tool is down (drawing) where the programmed Z is <= ``z_down`` (m, default
0: Z > 0 up, Z <= 0 down) and up elsewhere and before any Z is programmed. A move that changes
the tool state emits the tool event first and then its X Y motion in the new state.

Order within a line (LinuxCNC's): F, M3/M5, G4, G17, G20/G21, G61/G61.1/G64, G90/G91,
G90.1/G91.1, G94, motion, M0/M1/M2/M30. The program starts at X Y = 0 with the tool up; the
leading rapids with the tool up only position the tool, so the job starts where they end
(:attr:`Job.start`) and the planner approaches that point. Lengths are in m in the job
(program unit x 0.001 or 0.0254), feeds in m/s.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

from .job import (
    Arc,
    Blend,
    Dwell,
    Item,
    Job,
    JobError,
    Line,
    MIN_SEGMENT_LENGTH,
    ProgramStop,
    Source,
    ToolEvent,
    decode_job_bytes,
    make_arc,
)

MM = 1e-3
INCH = 0.0254

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)")
_LETTERS = set("NGMFXYZIJRPQ")

# G code (x10, integer) -> (modal group, name)
_G_CODES: Dict[int, str] = {
    0: "motion", 10: "motion", 20: "motion", 30: "motion",
    40: "dwell",
    170: "plane", 180: "plane", 190: "plane",
    200: "units", 210: "units",
    900: "distance", 910: "distance",
    901: "arc_distance", 911: "arc_distance",
    610: "path", 611: "path", 640: "path",
    940: "feed_mode",
}
_M_CODES: Dict[int, str] = {0: "stop", 1: "stop", 2: "stop", 30: "stop", 3: "tool", 5: "tool"}


@dataclass(frozen=True)
class GcodeOptions:
    """Interpretation settings.

    ``z_down`` (m): the tool is down where Z <= z_down. ``arc_abs_tolerance_mm`` /
    ``arc_abs_tolerance_in``: allowed end-radius mismatch in G21 / G20 (LinuxCNC's 0.002 mm /
    0.0002 in), plus ``arc_rel_tolerance`` x radius.
    """

    z_down: float = 0.0
    arc_abs_tolerance_mm: float = 0.002
    arc_abs_tolerance_in: float = 0.0002
    arc_rel_tolerance: float = 1e-4


@dataclass
class _Word:
    letter: str
    value: float
    text: str
    column: int


def _lex(line: str, lineno: int) -> Tuple[List[_Word], bool]:
    """Words of one line (comments removed); the flag is True for a lone ``%``."""
    words: List[_Word] = []
    i, n = 0, len(line)
    percent = None
    while i < n:
        ch = line[i]
        if ch in " \t\r\f\v":
            i += 1
        elif ch == "(":
            j = line.find(")", i + 1)
            k = line.find("(", i + 1)
            if j < 0:
                raise JobError(Source(lineno, i + 1), "comment '(' is not closed on its line")
            if 0 <= k < j:
                raise JobError(Source(lineno, k + 1), "nested comment '(' inside a comment")
            i = j + 1
        elif ch == ")":
            raise JobError(Source(lineno, i + 1), "')' without an opening '('")
        elif ch == ";":
            break
        elif ch == "%":
            percent = i
            i += 1
        elif ch.isalpha():
            letter = ch.upper()
            j = i + 1
            while j < n and line[j] in " \t":
                j += 1
            m = _NUMBER.match(line, j)
            if letter not in _LETTERS:
                raise JobError(Source(lineno, i + 1),
                               f"unsupported word '{letter}' (this interpreter reads "
                               "N G M F X Y Z I J R P Q only)")
            if not m:
                raise JobError(Source(lineno, i + 1), f"'{letter}' is not followed by a number")
            words.append(_Word(letter, float(m.group(0)), m.group(0), i + 1))
            i = m.end()
        else:
            raise JobError(Source(lineno, i + 1), f"unexpected character {ch!r}")
    if percent is not None:
        if words:
            raise JobError(
                Source(lineno, percent + 1), "'%' is only allowed alone on a line (file delimiter)"
            )
        return words, True
    return words, False


def _code_key(w: _Word) -> Optional[int]:
    k = round(w.value * 10.0)
    if abs(w.value * 10.0 - k) > 1e-6 or w.value < 0:
        return None
    return int(k)


def _code_text(w: _Word) -> str:
    k = _code_key(w)
    if k is None:
        return f"{w.letter}{w.text}"
    return f"{w.letter}{k // 10}" + (f".{k % 10}" if k % 10 else "")


class _Interpreter:
    def __init__(self, options: GcodeOptions) -> None:
        self.opt = options
        self.unit = MM
        self.absolute = True
        self.arc_absolute = False
        self.blend = Blend("blend")
        self.motion: Optional[int] = None  # 0, 10, 20, 30
        self.feed: Optional[float] = None  # m/s
        self.x = 0.0
        self.y = 0.0
        self.z: Optional[float] = None
        self.tool_down = False
        self.items: List[Item] = []
        self.started = False
        self.start = (0.0, 0.0)
        self.ended = False

    # -------------------------------------------------------------- one line
    def line(self, text: str, lineno: int) -> None:
        words, percent = _lex(text, lineno)
        if percent or not words:
            return
        n_value = None
        if words[0].letter == "N":
            w = words.pop(0)
            if w.value != int(w.value) or w.value < 0:
                raise JobError(
                    Source(lineno, w.column), f"line number N{w.text} must be a whole number >= 0"
                )
            n_value = int(w.value)
        src = Source(lineno, words[0].column if words else 1, n=n_value)
        groups: Dict[str, Tuple[int, _Word]] = {}
        values: Dict[str, _Word] = {}
        for w in words:
            s = Source(lineno, w.column, n=n_value)
            if w.letter == "N":
                raise JobError(s, "N (line number) must be the first word of its line")
            if w.letter in "GM":
                table = _G_CODES if w.letter == "G" else _M_CODES
                k = _code_key(w)
                if (
                    k is None
                    or (w.letter == "M" and k % 10)
                    or (k // (10 if w.letter == "M" else 1)) not in table
                ):
                    raise JobError(s, f"unsupported code {_code_text(w)}")
                key = k if w.letter == "G" else k // 10
                group = table[key] if w.letter == "G" else "m_" + table[key]
                if group in groups:
                    other = groups[group][1]
                    raise JobError(s, f"{_code_text(w)} and {_code_text(other)} (column "
                                      f"{other.column}) are in the same modal group on one line")
                if w.letter == "G" and key in (180, 190):
                    raise JobError(
                        s,
                        f"{_code_text(w)}: only the XY plane (G17) is supported on this "
                        "2-axis machine",
                    )
                groups[group] = (key, w)
            else:
                if w.letter in values:
                    raise JobError(s, f"'{w.letter}' appears twice on one line (first at column "
                                      f"{values[w.letter].column})")
                values[w.letter] = w
        self._execute(lineno, n_value, groups, values, src)

    def _src(self, lineno: int, n: Optional[int], w: Optional[_Word], fallback: Source) -> Source:
        return Source(lineno, w.column, n=n) if w is not None else fallback

    def _length(self, w: _Word) -> float:
        return w.value * self.unit

    def _execute(self, lineno, n, groups, values, src) -> None:
        def at(letter_or_word) -> Source:
            w = values.get(letter_or_word) if isinstance(letter_or_word, str) else letter_or_word
            return self._src(lineno, n, w, src)

        motion_word = groups.get("motion")
        motion = motion_word[0] if motion_word else None
        axis_words = [values[k] for k in "XYZ" if k in values]
        dwell = "dwell" in groups
        path = groups.get("path")
        # word usage
        if "P" in values and not (dwell or (path and path[0] == 640)):
            raise JobError(
                at("P"),
                "P is only used with G4 (dwell) or G64 (blend tolerance)"
                + ("; arc turns (G2/G3 P) are not supported" if motion in (20, 30) else ""),
            )
        if "Q" in values and not (path and path[0] == 640):
            raise JobError(at("Q"), "Q is only used with G64")
        if dwell and path and path[0] == 640:
            raise JobError(
                at(path[1]), "G4 and G64 on one line would share P: put them on separate lines"
            )
        if dwell and axis_words:
            raise JobError(at(axis_words[0]), "axis words on a G4 (dwell) line")
        # F
        if "F" in values:
            w = values["F"]
            if not (w.value > 0):
                raise JobError(at(w), f"feed F{w.text} must be > 0")
            f_unit = self.unit
            if "units" in groups:
                f_unit = MM if groups["units"][0] == 210 else INCH
            self.feed = w.value * f_unit / 60.0
        # M3 / M5
        if "m_tool" in groups:
            key, w = groups["m_tool"]
            self._emit(ToolEvent("spindle", key == 3, at(w)))
        # G4
        if dwell:
            w = values.get("P")
            if w is None:
                raise JobError(at(groups["dwell"][1]), "G4 needs P (the dwell in seconds)")
            if w.value < 0:
                raise JobError(at(w), f"dwell P{w.text} must be >= 0 s")
            self._emit(Dwell(w.value, at(groups["dwell"][1])))
        # G20 / G21
        if "units" in groups:
            self.unit = MM if groups["units"][0] == 210 else INCH
        # G61 / G61.1 / G64
        if path:
            key, w = path
            if key == 610:
                self.blend = Blend("exact_stop")
            elif key == 611:
                self.blend = Blend("exact_path")
            else:
                p = q = None
                if "P" in values:
                    if values["P"].value < 0:
                        raise JobError(at("P"), "G64 P (blend tolerance) must be >= 0")
                    p = self._length(values["P"])
                if "Q" in values:
                    if p is None:
                        raise JobError(at("Q"), "G64 Q needs P")
                    if values["Q"].value < 0:
                        raise JobError(at("Q"), "G64 Q must be >= 0")
                    q = self._length(values["Q"])
                self.blend = Blend("blend", p, q)
        if "distance" in groups:
            self.absolute = groups["distance"][0] == 900
        if "arc_distance" in groups:
            self.arc_absolute = groups["arc_distance"][0] == 901
        # motion
        if motion is not None:
            self.motion = motion
        arc_words = [values[k] for k in "IJR" if k in values]
        active = motion if motion is not None else (self.motion if axis_words else None)
        if arc_words and active not in (20, 30):
            raise JobError(at(arc_words[0]), f"{arc_words[0].letter} is only used with G2/G3 arcs")
        if axis_words and active is None:
            raise JobError(
                at(axis_words[0]), "axis word with no motion mode in effect (G0, G1, G2, G3)"
            )
        if active is not None and (axis_words or motion in (20, 30)):
            self._move(active, values, at, src if motion_word is None else at(motion_word[1]))
        # M0 / M1 / M2 / M30
        if "m_stop" in groups:
            key, w = groups["m_stop"]
            if key in (0, 1):
                self._emit(ProgramStop(key == 1, at(w)))
            else:
                self.ended = True

    # -------------------------------------------------------------- motion
    def _target(self, values) -> Tuple[float, float, Optional[float]]:
        x, y, z = self.x, self.y, self.z
        if "X" in values:
            x = self._length(values["X"]) + (0.0 if self.absolute else self.x)
        if "Y" in values:
            y = self._length(values["Y"]) + (0.0 if self.absolute else self.y)
        if "Z" in values:
            z = self._length(values["Z"]) + (0.0 if self.absolute or self.z is None else self.z)
        return x, y, z

    def _move(self, mode: int, values, at, src: Source) -> None:
        x, y, z = self._target(values)
        if mode in (20, 30) and not any(k in values for k in "XY"):
            raise JobError(
                src, f"G{mode // 10} needs X and/or Y (a full circle repeats the start point)"
            )
        if mode != 0 and self.feed is None:
            raise JobError(src, f"G{mode // 10} with no feed rate: set F first")
        if z is not None:
            down = z <= self.opt.z_down
            if down != self.tool_down:
                self.tool_down = down
                self._emit(ToolEvent("pen", down, at("Z")))
            self.z = z
        start = (self.x, self.y)
        end = (x, y)
        feed = None if mode == 0 else self.feed
        if mode in (0, 10):
            if math.hypot(x - self.x, y - self.y) > MIN_SEGMENT_LENGTH:
                self._emit(Line(start, end, self.tool_down, mode == 0, feed, self.blend, src))
        else:
            self._emit(self._arc(mode == 30, start, end, values, at, src))
        self.x, self.y = x, y

    def _arc(self, ccw: bool, start, end, values, at, src: Source):
        abs_tol = (
            self.opt.arc_abs_tolerance_mm * MM
            if self.unit == MM
            else self.opt.arc_abs_tolerance_in * INCH
        )
        chord = math.hypot(end[0] - start[0], end[1] - start[1])
        same = chord <= MIN_SEGMENT_LENGTH
        kw = dict(
            tool_down=self.tool_down, rapid=False, feed=self.feed, blend=self.blend, source=src
        )
        if "R" in values:
            if "I" in values or "J" in values:
                raise JobError(at("R"), "an arc takes either R or I/J, not both")
            w = values["R"]
            r = self._length(w)
            if r == 0:
                raise JobError(at(w), "arc radius R is 0")
            if same:
                raise JobError(
                    at(w), "R-form arc with its end point at its start: a full circle needs I/J"
                )
            half = 0.5 * chord
            excess = half - abs(r)
            if excess > abs_tol + self.opt.arc_rel_tolerance * abs(r):
                raise JobError(at(w), f"arc radius R{w.text} ({abs(r) / self.unit:.6g}) is "
                                      f"smaller than half the distance to the end point "
                                      f"({half / self.unit:.6g})")
            h = math.sqrt(max(r * r - half * half, 0.0))
            ux, uy = (end[0] - start[0]) / chord, (end[1] - start[1]) / chord
            # centre left of the chord for a short CCW arc
            side = 1.0 if (ccw != (r < 0)) else -1.0
            mx, my = 0.5 * (start[0] + end[0]), 0.5 * (start[1] + end[1])
            center = (mx - side * h * uy, my + side * h * ux)
            return make_arc(start, end, center, ccw, False, **kw)
        if "I" not in values and "J" not in values:
            raise JobError(src, "an arc needs I/J (centre) or R (radius)")
        first = values.get("I") or values.get("J")
        if self.arc_absolute:
            if "I" not in values or "J" not in values:
                raise JobError(
                    at(first), "in G90.1 (absolute arc centre) an arc needs both I and J"
                )
            center = (self._length(values["I"]), self._length(values["J"]))
        else:
            ci = self._length(values["I"]) if "I" in values else 0.0
            cj = self._length(values["J"]) if "J" in values else 0.0
            center = (start[0] + ci, start[1] + cj)
        r0 = math.hypot(start[0] - center[0], start[1] - center[1])
        r1 = math.hypot(end[0] - center[0], end[1] - center[1])
        if r0 <= MIN_SEGMENT_LENGTH:
            raise JobError(at(first), "arc centre at its start point (radius 0)")
        tol = abs_tol + self.opt.arc_rel_tolerance * r0
        if abs(r1 - r0) > tol:
            raise JobError(at(first), f"arc end point is not on the arc's circle: radius at start "
                                      f"{r0 / self.unit:.6g}, at end {r1 / self.unit:.6g} "
                                      f"(difference {abs(r1 - r0) / self.unit:.6g} > tolerance "
                                      f"{tol / self.unit:.6g})")
        if same:
            return make_arc(start, start, center, ccw, True, **kw)
        # move the centre onto the perpendicular bisector so the arc passes through both points
        mx, my = 0.5 * (start[0] + end[0]), 0.5 * (start[1] + end[1])
        nx, ny = -(end[1] - start[1]) / chord, (end[0] - start[0]) / chord
        d = (center[0] - mx) * nx + (center[1] - my) * ny
        center = (mx + d * nx, my + d * ny)
        return make_arc(start, end, center, ccw, False, **kw)

    def _emit(self, item: Item) -> None:
        if isinstance(item, Line) and not self.started and item.rapid and not item.tool_down:
            return  # leading positioning rapid: the job starts where it ends
        if isinstance(item, (Line, Arc)):
            if not self.started:
                self.started = True
                self.start = item.start
        self.items.append(item)

    def finish(self, name: str) -> Job:
        if not any(isinstance(it, (Line, Arc)) for it in self.items):
            raise JobError(Source(), "empty job: the program has no X/Y motion")
        return Job(tuple(self.items), self.start, "gcode", name)


def parse_gcode(text, options: Optional[GcodeOptions] = None, name: str = "") -> Job:
    """Interpret G-code as a :class:`Job` in m.

    The text is a str, or bytes checked by :func:`~pantograph_kinematics.job.decode_job_bytes`;
    raise :class:`JobError` naming the line and column.
    """
    if isinstance(text, (bytes, bytearray)):
        text = decode_job_bytes(bytes(text))
    elif not isinstance(text, str):
        raise JobError(Source(), f"G-code must be text, got {type(text).__name__}")
    else:
        text = decode_job_bytes(text.encode("utf-8", "surrogatepass"))
    interp = _Interpreter(options or GcodeOptions())
    for lineno, line in enumerate(text.split("\n"), start=1):
        interp.line(line, lineno)
        if interp.ended:
            break
    return interp.finish(name)


__all__ = ["GcodeOptions", "INCH", "MM", "parse_gcode"]
