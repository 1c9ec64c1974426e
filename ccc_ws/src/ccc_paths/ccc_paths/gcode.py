# SPDX-License-Identifier: Apache-2.0
"""
G-code in: the RS274/NGC subset a planar contour needs, read into moves.

Why our own reader and not a PyPI parser (checked Dec 2026):

- ``gcodeparser`` 0.3.0 (MIT, maintained) is a regular expression for 3-D printer G-code: it
  silently drops the words after a ``( )`` comment (``G1 X1 (c) Y2`` gives only X1), skips
  modal lines without a G word (``X5 Y3`` gives nothing), turns a word without a number into
  ``True``, keeps no modal state, does no arc geometry and reports no column;
- ``pygcode`` 0.2.1 (GPL-3.0, last release 2017) and ``gcode-machine`` 1.0.3 (GPL-3.0) would make
  this Apache-2.0 package GPL; neither reports columns, and gcode-machine is regular
  expressions that accept malformed words.

So none checks what a nanometre stage needs, and the subset is small: a tokenizer (one regular
expression per word, with its column) plus the modal state below is about as long as the checks
that any library would still need around it.

The subset (anything else is one :class:`~ccc_paths.toolpath.ProgramError`, nothing partial):

- ``G0`` rapid line (``Move.rapid``, no feed), ``G1`` feed line, ``G2``/``G3`` arcs in the XY
  plane, clockwise/counter-clockwise: centre form ``I``/``J`` (centre = start + (I, J), in either
  distance mode; ``start == end`` is a full circle) or radius form ``R`` (``R > 0``: the arc of at
  most 180 deg, ``R < 0``: the one of more than 180 deg; a full circle cannot be written with R);
  ``G80`` cancels the motion mode. Motion is modal: ``X5 Y3`` repeats the last G0/G1/G2/G3.
- ``G4 P<seconds>`` dwell (``P0`` is no dwell); no axis words in its block.
- ``G17`` (the only plane; ``G18``/``G19`` are refused), ``G20``/``G21`` inch/mm (positions,
  I/J/R and F are converted to mm: 25.4 mm per inch), ``G90``/``G91`` absolute/incremental,
  ``G94`` units per minute (the only feed mode), and ``G40``, ``G49``, ``G54`` (cutter
  compensation off, no tool length offset, the first work system): the state this reader is
  always in, accepted so that CAM preambles read.
- ``F`` feed in units per minute, modal, converted to mm/s: ``feed = F * unit / 60`` (unit = 1
  mm or 25.4 mm); a G1/G2/G3 move before any ``F`` is an error.
- ``Z`` only at one height: the first Z sets it, a later different Z (or a non-zero G91 Z) is
  refused, since the stage moves in XY only.
- Comments ``( ... )`` (not nested) and ``;`` to the end of the line; ``N`` line numbers (first
  word of a line); ``M2``/``M30`` end the program (later lines are not read); ``%`` tape
  markers (a program opened by ``%`` ends at the next ``%``). Words are case-insensitive,
  ``X1.``, ``X.5``, ``X+1`` and ``G01`` read as usual; no parameters, expressions or O-words.

Within a block the modes act first, as NGC orders them: ``G20 G91 G1 X1 F10`` moves 1 inch
incrementally at 10 in/min, whatever the order of the words.

The tool starts at the program origin (0, 0): a program that does not start there should begin
with a G0 to its first point (the placement's offset says where the origin is on the stage).
Moves of zero length (e.g. a G0 to where the tool is) are dropped.

Arc end-point check (the centre form): with r0 = |start - centre|, r1 = |end - centre| (program mm)
the arc is accepted when

    |r1 - r0| <= ARC_RELATIVE_TOLERANCE * max(r0, r1) + ARC_ABSOLUTE_TOLERANCE        (1)

i.e. 0.1 % of the radius plus a float floor of 1e-9 mm. Relative, because the placement scales
program units: an absolute tolerance in program mm, of the order of 0.01 mm as CNC controls
have, is the whole radius of a 10 um arc written in true mm. An accepted centre is then moved
onto the perpendicular bisector of start and end (the nearest such point), so the arc passes
exactly through both points, as a CNC's centre-point correction does.

The radius form: with chord q = |end - start| the centre is

    centre = (start + end) / 2 + sign * sqrt(R^2 - (q / 2)^2) * n                         (2)

where n is the unit chord normal to the right of the motion for G2 (left for G3) and sign = +1
for R > 0, -1 for R < 0; R shorter than q/2 by no more than (1) is taken as a half circle.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import os
import re
import stat
from typing import Optional

from ccc_paths.toolpath import Move, Point, ProgramError, SourceLocation

MM_PER_INCH = 25.4
SECONDS_PER_MINUTE = 60.0
ARC_RELATIVE_TOLERANCE = 1e-3
ARC_ABSOLUTE_TOLERANCE = 1e-9  # program mm: float rounding only
#: Two points closer than this (program mm, relative to the coordinates' size) are the same point.
SAME_POINT_RELATIVE = 1e-12
START: Point = (0.0, 0.0)

_NUMBER = re.compile(r"\s*([+-]?(?:\d+(?:\.\d*)?|\.\d+))")
_SPACE = re.compile(r"\s+")
#: A word (no O-words: they take keywords), a closed comment without '(' inside, or ';'.
_TOKEN = re.compile(
    r"[ \t]*(?:([A-NP-Za-np-z])[ \t]*([+-]?(?:\d+(?:\.\d*)?|\.\d+))|\([^()]*\)|(;))"
)

#: G code (x10, so G90.1 is 901) -> modal group; the only codes read.
_G_GROUPS = {
    0: "motion",
    10: "motion",
    20: "motion",
    30: "motion",
    800: "motion",
    40: "dwell",
    170: "plane",
    200: "units",
    210: "units",
    900: "distance",
    910: "distance",
    940: "feed mode",
    400: "cutter compensation",
    490: "tool length offset",
    540: "work system",
}
#: Codes refused with a specific reason (x10, as above).
_G_REFUSED = {
    180: "only the XY plane (G17) is supported: the stage moves in XY",
    190: "only the XY plane (G17) is supported: the stage moves in XY",
    410: "cutter radius compensation is not supported: program the contour itself",
    420: "cutter radius compensation is not supported: program the contour itself",
    430: "tool length offsets are not supported (no Z axis)",
    610: "path control modes are not supported: the planner's contour tolerance sets the corners",
    611: "path control modes are not supported: the planner's contour tolerance sets the corners",
    640: "path control modes are not supported: the planner's contour tolerance sets the corners",
    901: "arc distance modes are not supported: I/J are always relative to the arc's start",
    911: "arc distance modes are not supported: I/J are always relative to the arc's start",
    920: "coordinate offsets are not supported: use the placement's offset",
    930: "only feed in units per minute (G94) is supported",
    950: "only feed in units per minute (G94) is supported",
}
_G_SUPPORTED = "G0 G1 G2 G3 G4 G17 G20 G21 G40 G49 G54 G80 G90 G91 G94"
_M_END = (2, 30)
_AXIS_LETTERS = ("X", "Y", "Z", "I", "J", "R")
_LETTER_REFUSED = {
    "K": "K (arc centre in Z) belongs to G18/G19; in G17 arcs give I and J",
    "S": "spindle speed is not supported; remove S words",
    "T": "tools are not supported; remove T words",
    "O": "O-words (subroutines, loops) are not supported",
    "E": "E words are not supported (numbers are written without exponent: 0.001, not 1e-3)",
}


@dataclass(frozen=True)
class _Word:
    letter: str
    value: float
    column: int


def read_gcode(path: str | os.PathLike[str]) -> list[Move]:
    """Read a G-code file (UTF-8) into moves in program mm and mm/s; raises ProgramError."""
    return parse_gcode(read_text(path), file=os.fspath(path))


#: The largest program read, in bytes and lines: a line takes about 30 us and 0.65 kB to parse
#: (measured, 200,000 lines: 5.9 s, 130 MiB), so a program file costs at most about 3 s to read;
#: its moves are bounded again by MAX_PROGRAM_MOVES (program_path) before they are planned.
MAX_PROGRAM_BYTES = 16 * 1024 * 1024
MAX_PROGRAM_LINES = 100_000


def read_text(path: str | os.PathLike[str]) -> str:
    """
    The text of a program file (UTF-8, a leading byte-order mark dropped).

    An unreadable or non-UTF-8 file is a ProgramError naming the file (and the line of a bad byte).
    Only a regular file is read: a FIFO would block the open until a writer comes (forever, for
    a node that cannot be stopped then), a device or a directory never ends or is not text. The
    file is opened non-blocking and checked before anything is read; beyond MAX_PROGRAM_BYTES it
    is refused unread.
    """
    name = os.fspath(path)
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as error:
        raise ProgramError(
            None, f"{name}: cannot read the program ({error.strerror}); check the path"
        ) from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        kind = (
            "a FIFO" if stat.S_ISFIFO(info.st_mode)
            else "a directory" if stat.S_ISDIR(info.st_mode)
            else "a device" if stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode)
            else "a socket" if stat.S_ISSOCK(info.st_mode) else "not a file"
        )
        raise ProgramError(
            None, f"{name}: not a regular file ({kind}); give a G-code or CSV file"
        )
    with os.fdopen(fd, "rb") as stream:
        if info.st_size > MAX_PROGRAM_BYTES:
            raise ProgramError(
                None, f"{name}: program too long: {info.st_size} bytes, limit "
                f"{MAX_PROGRAM_BYTES} bytes; split the program"
            )
        try:
            raw = stream.read(MAX_PROGRAM_BYTES + 1)
        except OSError as error:
            raise ProgramError(
                None, f"{name}: cannot read the program ({error.strerror}); check the path"
            ) from None
    lines = raw.count(b"\n") + (not raw.endswith(b"\n"))
    if len(raw) > MAX_PROGRAM_BYTES or lines > MAX_PROGRAM_LINES:
        raise ProgramError(
            None, f"{name}: program too long: {lines} lines, limit {MAX_PROGRAM_LINES} lines "
            f"({MAX_PROGRAM_BYTES} bytes); split the program or merge its collinear moves"
        )
    try:
        return raw.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as error:
        line = raw.count(b"\n", 0, error.start) + 1
        column = error.start - (raw.rfind(b"\n", 0, error.start) + 1) + 1
        raise ProgramError(
            SourceLocation(name, line, column),
            f"byte 0x{raw[error.start]:02x} is not UTF-8 text; save the program as UTF-8 "
            "(or ASCII)",
        ) from None


def parse_gcode(text: str, file: str = "<string>") -> list[Move]:
    """Parse G-code text into moves (program mm, mm/s); raises ProgramError at the first fault."""
    return _Reader(file).run(text)


class _Reader:
    """The modal state of one program run (positions in mm, feed in mm/s)."""

    def __init__(self, file: str) -> None:
        self.file = file
        self.position: Point = START
        self.unit = 1.0  # mm per program unit
        self.incremental = False
        self.motion: Optional[int] = None  # G code x10: 0, 10, 20, 30; None after G80
        self.feed: Optional[float] = None
        self.z: Optional[float] = None
        self.z_source: Optional[SourceLocation] = None
        self.moves: list[Move] = []

    def at(self, line: int, column: int) -> SourceLocation:
        return SourceLocation(self.file, line, column)

    def word_error(self, number: int, word: _Word, message: str) -> ProgramError:
        return ProgramError(self.at(number, word.column), message)

    def run(self, text: str) -> list[Move]:
        opened = False
        blocks_seen = False
        for number, raw in enumerate(text.split("\n"), start=1):
            line = raw.rstrip("\r")
            if line.strip() == "%":
                if opened or blocks_seen:
                    break
                opened = True
                continue
            words = self.tokenize(line, number)
            if not words:
                continue
            blocks_seen = True
            if self.execute(words, number):
                break
        if not self.moves:
            raise ProgramError(
                None, f"{self.file}: the program has no moves; give at least one G0/G1/G2/G3 move"
            )
        return self.moves

    def tokenize(self, line: str, number: int) -> list[_Word]:
        """The words of one line with their 1-based columns; comments dropped."""
        words: list[_Word] = []
        index = 0
        length = len(line)
        while index < length:
            fast = _TOKEN.match(line, index)
            if fast is not None:  # the common, well-formed case; anything else is read below
                index = fast.end()
                letter = fast.group(1)
                if letter is not None:
                    value = float(fast.group(2))
                    if math.isfinite(value):
                        words.append(_Word(letter.upper(), value, fast.start(1) + 1))
                        continue
                    index = fast.start(1)
                elif fast.group(3) is not None:
                    break
                else:
                    continue
            char = line[index]
            if char.isspace():
                index = _SPACE.match(line, index).end()
                continue
            column = index + 1
            if char == ";":
                break
            if char == "(":
                close = line.find(")", index + 1)
                nested = line.find("(", index + 1)
                if close < 0:
                    raise ProgramError(
                        self.at(number, column),
                        "comment '(' is not closed; add ')' on the same line",
                    )
                if 0 <= nested < close:
                    raise ProgramError(
                        self.at(number, nested + 1),
                        "nested '(' inside a comment; comments cannot be nested",
                    )
                index = close + 1
                continue
            if not (char.isascii() and char.isalpha()):
                raise ProgramError(self.at(number, column), _bad_character(char, not words))
            letter = char.upper()
            if letter == "O":  # O-words carry keywords, not numbers: refuse before reading on
                raise ProgramError(self.at(number, column), _LETTER_REFUSED["O"])
            match = _NUMBER.match(line, index + 1)
            if match is None:
                after = _SPACE.match(line, index + 1)
                following = after.end() if after else index + 1
                if following < length and line[following] in "#[":
                    raise ProgramError(
                        self.at(number, following + 1), _bad_character(line[following], False)
                    )
                raise ProgramError(
                    self.at(number, column),
                    f"word '{char}' has no number; write it as e.g. {letter}1.5",
                )
            value = float(match.group(1))
            if not math.isfinite(value):
                raise ProgramError(
                    self.at(number, column), f"{letter} value is too large to be a number"
                )
            words.append(_Word(letter, value, column))
            index = match.end()
        return words

    def execute(self, words: list[_Word], number: int) -> bool:
        """Run one block; True when it ends the program (M2/M30)."""
        codes: dict[str, _Word] = {}  # G modal group -> word
        values: dict[str, _Word] = {}  # other letters
        end = False
        for position, word in enumerate(words):
            if word.letter == "N":
                if position != 0:
                    raise self.word_error(
                        number, word, "N (line number) must be the first word of a line"
                    )
                if word.value < 0 or word.value != int(word.value):
                    raise self.word_error(
                        number, word, "N (line number) must be a whole number >= 0"
                    )
                continue
            if word.letter == "G":
                group = self.g_group(word, number)
                if group in codes:
                    raise self.word_error(
                        number,
                        word,
                        f"G{_code_text(word.value)} and G{_code_text(codes[group].value)} are "
                        f"both {group} codes; one per line",
                    )
                codes[group] = word
                continue
            if word.letter == "M":
                if word.value not in _M_END:
                    raise self.word_error(
                        number,
                        word,
                        f"M{_code_text(word.value)} is not supported; only M2 and M30 "
                        "(program end) are",
                    )
                if end:
                    raise self.word_error(number, word, "two program ends (M2/M30) on one line")
                end = True
                continue
            if word.letter in _LETTER_REFUSED:
                raise self.word_error(number, word, _LETTER_REFUSED[word.letter])
            if word.letter not in ("F", "P") + _AXIS_LETTERS:
                raise self.word_error(
                    number,
                    word,
                    f"{word.letter} words are outside the supported subset "
                    "(G M N F P X Y Z I J R); remove it",
                )
            if word.letter in values:
                raise self.word_error(
                    number, word, f"{word.letter} appears twice on one line; give it once"
                )
            values[word.letter] = word
        self.apply_modes(codes, values, number)
        self.move(codes, values, number)
        return end

    def g_group(self, word: _Word, number: int) -> str:
        code = round(word.value * 10)
        if abs(code - word.value * 10) > 1e-6:
            raise self.word_error(number, word, f"G{word.value:g} is not a G code")
        if code in _G_REFUSED:
            raise self.word_error(number, word, f"G{_code_text(word.value)}: {_G_REFUSED[code]}")
        if code not in _G_GROUPS:
            raise self.word_error(
                number,
                word,
                f"G{_code_text(word.value)} is outside the supported subset ({_G_SUPPORTED}); "
                "remove it",
            )
        return _G_GROUPS[code]

    def apply_modes(
        self, codes: dict[str, _Word], values: dict[str, _Word], number: int
    ) -> None:
        """Units, distance mode and feed: they hold for this block's own numbers already."""
        if "units" in codes:
            self.unit = MM_PER_INCH if round(codes["units"].value) == 20 else 1.0
        if "distance" in codes:
            self.incremental = round(codes["distance"].value) == 91
        if "F" in values:
            word = values["F"]
            if word.value <= 0:
                raise self.word_error(
                    number,
                    word,
                    f"feed F{word.value:g} must be > 0 (units per minute)",
                )
            self.feed = word.value * self.unit / SECONDS_PER_MINUTE
        if "P" in values and "dwell" not in codes:
            raise ProgramError(
                self.at(number, values["P"].column),
                "P is only read with G4 (dwell seconds); remove it",
            )
        if "dwell" in codes:
            self.dwell(codes["dwell"], values, number)
        if "motion" in codes:
            code = round(codes["motion"].value * 10)
            self.motion = None if code == 800 else code

    def dwell(self, code: _Word, values: dict[str, _Word], number: int) -> None:
        where = self.at(number, code.column)
        axis = [values[letter] for letter in _AXIS_LETTERS if letter in values]
        if axis:
            raise ProgramError(
                self.at(number, axis[0].column),
                f"{axis[0].letter} on a G4 line; put the dwell on a line of its own",
            )
        if "P" not in values:
            raise ProgramError(where, "G4 needs P, the dwell in seconds (e.g. G4 P0.5)")
        seconds = values["P"].value
        if seconds < 0:
            raise ProgramError(
                self.at(number, values["P"].column), f"dwell P{seconds:g} must be >= 0 seconds"
            )
        if seconds > 0:
            self.moves.append(
                Move(
                    kind="dwell",
                    start=self.position,
                    end=self.position,
                    source=where,
                    dwell_time=seconds,
                )
            )

    def move(self, codes: dict[str, _Word], values: dict[str, _Word], number: int) -> None:
        axis = [values[letter] for letter in _AXIS_LETTERS if letter in values]
        if not axis:
            return
        motion_word = codes.get("motion")
        column = motion_word.column if motion_word is not None else axis[0].column
        where = self.at(number, column)
        if self.motion is None:
            raise ProgramError(
                self.at(number, axis[0].column),
                f"{axis[0].letter} with no motion mode; give G0, G1, G2 or G3 first",
            )
        arc = self.motion in (20, 30)
        for letter in ("I", "J", "R"):
            if letter in values and not arc:
                raise ProgramError(
                    self.at(number, values[letter].column),
                    f"{letter} is only read with G2/G3 arcs; remove it",
                )
        if "Z" in values:
            self.check_z(values["Z"], number)
            if len(axis) == 1:
                return  # Z at the one height: no XY motion
        end = self.target(values)
        if self.motion != 0 and self.feed is None and (arc or end != self.position):
            raise ProgramError(
                where, "feed move before any F; give the feed (units per minute), e.g. F60"
            )
        if arc:
            self.arc(values, end, where)
        elif end != self.position:
            self.moves.append(
                Move(
                    kind="line",
                    start=self.position,
                    end=end,
                    source=where,
                    feed=None if self.motion == 0 else self.feed,
                    rapid=self.motion == 0,
                )
            )
        self.position = end

    def target(self, values: dict[str, _Word]) -> Point:
        x, y = self.position
        if "X" in values:
            x = values["X"].value * self.unit + (x if self.incremental else 0.0)
        if "Y" in values:
            y = values["Y"].value * self.unit + (y if self.incremental else 0.0)
        return (x, y)

    def check_z(self, word: _Word, number: int) -> None:
        where = self.at(number, word.column)
        height = word.value * self.unit
        if self.incremental:
            if height != 0.0:
                raise ProgramError(
                    where,
                    f"Z move (G91 Z{word.value:g}): the stage moves in XY only; remove Z words "
                    "or keep Z constant",
                )
            return
        if self.z is None:
            self.z, self.z_source = height, where
        elif abs(height - self.z) > SAME_POINT_RELATIVE * max(1.0, abs(self.z)) + 1e-9:
            raise ProgramError(
                where,
                f"Z move to {height:g} mm from Z {self.z:g} mm (set at {self.z_source}): the "
                "stage moves in XY only; remove Z words or keep Z constant",
            )

    def arc(self, values: dict[str, _Word], end: Point, where: SourceLocation) -> None:
        clockwise = self.motion == 20
        name = "G2" if clockwise else "G3"
        start = self.position
        has_centre = "I" in values or "J" in values
        if has_centre and "R" in values:
            raise ProgramError(
                self.at(where.line, values["R"].column),
                f"{name} with both I/J and R; give the centre (I/J) or the radius (R), not both",
            )
        if not has_centre and "R" not in values:
            raise ProgramError(
                where, f"{name} needs the centre (I/J, relative to the start) or the radius R"
            )
        scale = max(1.0, abs(start[0]), abs(start[1]), abs(end[0]), abs(end[1]))
        if math.dist(start, end) <= SAME_POINT_RELATIVE * scale:
            end = start  # a full circle, whatever float rounding G91 or G20 left
        if "R" in values:
            centre = self.radius_centre(values["R"], start, end, clockwise, where)
        else:
            centre = self.centre(values, start, end, where, name)
        self.moves.append(
            Move(
                kind="arc",
                start=start,
                end=end,
                source=where,
                feed=self.feed,
                center=centre,
                clockwise=clockwise,
            )
        )
        self.position = end

    def centre(
        self, values: dict[str, _Word], start: Point, end: Point, where: SourceLocation, name: str
    ) -> Point:
        """The I/J centre, checked by (1) and moved onto the bisector of start and end."""
        offset_i = values["I"].value * self.unit if "I" in values else 0.0
        offset_j = values["J"].value * self.unit if "J" in values else 0.0
        centre = (start[0] + offset_i, start[1] + offset_j)
        r0 = math.dist(start, centre)
        r1 = math.dist(end, centre)
        if r0 <= ARC_ABSOLUTE_TOLERANCE:
            raise ProgramError(where, f"{name} with I/J of zero: the centre is the start point")
        tolerance = ARC_RELATIVE_TOLERANCE * max(r0, r1) + ARC_ABSOLUTE_TOLERANCE
        if abs(r1 - r0) > tolerance:
            raise ProgramError(
                where,
                f"{name} end point is {r1:.6g} mm from the centre but the start is {r0:.6g} mm "
                f"(differ by {abs(r1 - r0):.3g} mm, more than {tolerance:.3g} mm = 0.1 % of the "
                "radius); correct the end point or I/J (the centre relative to the start)",
            )
        if end == start:
            return centre
        mid = ((start[0] + end[0]) / 2.0, (start[1] + end[1]) / 2.0)
        chord = (end[0] - start[0], end[1] - start[1])
        q = math.hypot(*chord)
        normal = (-chord[1] / q, chord[0] / q)
        along = (centre[0] - mid[0]) * normal[0] + (centre[1] - mid[1]) * normal[1]
        return (mid[0] + along * normal[0], mid[1] + along * normal[1])

    def radius_centre(
        self, word: _Word, start: Point, end: Point, clockwise: bool, where: SourceLocation
    ) -> Point:
        """The centre of the R form, (2)."""
        name = "G2" if clockwise else "G3"
        radius = word.value * self.unit
        if end == start:
            raise ProgramError(
                where,
                f"{name} with R and the end point equal to the start: a full circle needs the "
                "centre form (I/J)",
            )
        if radius == 0.0:
            raise ProgramError(
                self.at(where.line, word.column), f"{name} with R0; R must not be 0"
            )
        chord = (end[0] - start[0], end[1] - start[1])
        q = math.hypot(*chord)
        half = q / 2.0
        excess = half - abs(radius)
        if excess > ARC_RELATIVE_TOLERANCE * abs(radius) + ARC_ABSOLUTE_TOLERANCE:
            raise ProgramError(
                self.at(where.line, word.column),
                f"{name} radius {abs(radius):.6g} mm is shorter than half the distance to the "
                f"end point ({half:.6g} mm); make |R| at least {half:.6g} mm or correct the end",
            )
        height = math.sqrt(max(radius * radius - half * half, 0.0))
        # the centre of the short arc lies right of the chord for G2, left for G3
        side = -1.0 if clockwise else 1.0
        sign = 1.0 if radius > 0 else -1.0
        normal = (-chord[1] / q, chord[0] / q)  # left of the motion
        mid = ((start[0] + end[0]) / 2.0, (start[1] + end[1]) / 2.0)
        return (
            mid[0] + side * sign * height * normal[0],
            mid[1] + side * sign * height * normal[1],
        )


def _code_text(value: float) -> str:
    return f"{value:g}"


def _bad_character(char: str, line_start: bool) -> str:
    if char == "/" and line_start:
        return "block delete '/' is not supported; remove the '/' (or the line)"
    if char in "#[":
        return f"'{char}': parameters and expressions are not supported; write plain numbers"
    if char == "%":
        return "'%' is only read alone on a line (tape marker)"
    if char.isdigit() or char in ".+-":
        return f"malformed number: {char!r} follows a complete word; write e.g. X1.25"
    return f"unexpected character {char!r}; a word is a letter followed by a number"
