"""Typed, immutable descriptions of a simple catenary and a lumped-mass pantograph.

Everything is in SI units. Each numeric field carries its allowed range in the dataclass
metadata; `validate` checks a whole description and names the offending field. Values whose
provenance is weak are listed, with their sources, in docs/model.md.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import sys
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

GRAVITY = 9.81


from .errors import InputFileError, ModelError, OptionError  # noqa: F401 - ModelError is the model's error
from .survey import Line, Survey, check_survey, read_survey_csv


def _f(default, lo, hi, doc=""):
    return field(default=default, metadata={"range": (lo, hi), "doc": doc})


def _choice(default, choices, doc=""):
    """A field whose value is one of `choices` (strings), or a tuple of them when default is one."""
    return field(default=default, metadata={"choices": tuple(choices), "doc": doc})


def _flag(default: bool, doc=""):
    return field(default=default, metadata={"flag": True, "doc": doc})


def _nested(factory):
    return field(default_factory=factory)


@dataclass(frozen=True)
class WireProperties:
    linear_mass_kg_per_m: float = _f(1.35, 0.05, 20.0)
    tension_N: float = _f(22000.0, 1000.0, 100000.0)
    youngs_modulus_Pa: float = _f(1.0e11, 1.0e9, 5.0e11)
    area_m2: float = _f(150e-6, 1e-6, 1e-3)
    bending_stiffness_N_m2: float = _f(195.0, 0.0, 1.0e4, "EI of the wire as a beam (0: a pure cable, the paper's "
                                                         "element); defaults from the 2015 benchmark's data set")

    @property
    def axial_rigidity_N(self) -> float:
        return self.youngs_modulus_Pa * self.area_m2

    @property
    def weight_N_per_m(self) -> float:
        return self.linear_mass_kg_per_m * GRAVITY


def _messenger():
    return WireProperties(1.08, 16000.0, 0.97e11, 120e-6, 131.7)


@dataclass(frozen=True)
class DropperProperties:
    linear_mass_kg_per_m: float = _f(0.117, 0.0, 5.0)
    stiffness_N_per_m: float = _f(200e3, 1e3, 1e8, "spring rate in tension; slack in compression")
    contact_clamp_kg: float = _f(0.195, 0.0, 5.0, "clamp on the contact wire (assignment unverified)")
    messenger_clamp_kg: float = _f(0.165, 0.0, 5.0, "clamp on the messenger (assignment unverified)")
    slack_in_compression: bool = _flag(True, "droppers carry no compression (false: bilateral, for sensitivity "
                                             "studies only)")


@dataclass(frozen=True)
class SteadyArm:
    """A hinged arm from a pole-side point to the contact wire at each support (a cable element)."""

    length_m: float = _f(1.0, 0.2, 5.0, "horizontal length, hinge to registration point (assumed)")
    mass_kg: float = _f(1.0, 0.0, 20.0, "assumed")
    axial_rigidity_N: float = _f(1.0e7, 1.0e4, 1.0e10, "assumed: stiff tube")


@dataclass(frozen=True)
class StitchWire:
    """A stitch wire at every support (a stitched catenary): clamped to the messenger at
    length_m/2 either side of the support, it hangs the contact wire by its own droppers at
    dropper_offsets_m either side (their pre-sag dropper_presag_m). length_m = 0: none."""

    length_m: float = _f(0.0, 0.0, 50.0, "along the track, centred on each support; 0: a simple catenary")
    tension_N: float = _f(3500.0, 100.0, 20000.0, "installed tension, at its clamps")
    linear_mass_kg_per_m: float = _f(0.31, 0.01, 5.0)
    axial_rigidity_N: float = _f(3.85e6, 1.0e5, 1.0e9, "EA")
    bending_stiffness_N_m2: float = _f(0.0, 0.0, 1.0e4, "EI")
    clamp_kg: float = _f(0.2, 0.0, 5.0, "each of its two clamps on the messenger")
    dropper_offsets_m: tuple = (2.5, 7.0)
    dropper_presag_m: tuple = (0.0, 0.0)

    @property
    def present(self) -> bool:
        return self.length_m > 0.0


@dataclass(frozen=True)
class Overlap:
    """Where two tension sections meet: over `spans` spans both sections' wires run side by side
    (docs/model.md, *Tension sections and overlaps*); every value assumed."""

    spans: int = _f(3, 2, 5, "spans the two sections share")
    separation_m: float = _f(0.2, 0.0, 0.8, "lateral distance between the two contact wires at the overlap's "
                                            "supports (assumed)")
    rise_m: float = _f(0.5, 0.05, 1.5, "the out-of-running contact wire's height above the design at the "
                                       "overlap's outer support (assumed), linear to 0 at its middle")


@dataclass(frozen=True)
class TensionSection:
    """Section `index` (from 0) of a line: its wires run from support `first` to support `last`."""

    index: int
    first: int
    last: int


@dataclass(frozen=True)
class Catenary:
    spans: int = _f(10, 1, 200)
    span_length_m: float = _f(55.0, 10.0, 100.0)
    dropper_positions_m: tuple = (4.5, 10.25, 16.0, 21.75, 27.5, 33.25, 39.0, 44.75, 50.5)
    dropper_presag_m: tuple = (0.0, 0.024, 0.041, 0.052, 0.055, 0.052, 0.041, 0.024, 0.0)
    encumbrance_m: float = _f(1.2, 0.3, 3.0)
    contact_wire_height_m: float = _f(5.3, 3.0, 8.0)
    stagger_m: float = _f(0.2, 0.0, 0.4, "contact wire, alternating sign from support to support")
    messenger_stagger_m: float = _f(0.2, 0.0, 0.4, "assumed equal to the contact wire's")
    anchor_offset_m: float = _f(10.0, 1.0, 100.0, "wire ends beyond the first and last support (assumed)")
    messenger_support: str = _choice("swing", ("swing", "fixed"),
                                     "swing: the cantilever holds the messenger vertically and laterally and "
                                     "swings along the track (x free); fixed: held in x too")
    contact_wire_ends: tuple = _choice(("weight", "weight"), ("weight", "anchor"),
                                       "first and last end: balance weight (constant tension, free along the "
                                       "track) or fixed anchor")
    messenger_ends: tuple = _choice(("weight", "weight"), ("weight", "anchor"), "as contact_wire_ends")
    tensioner_ratio: float = _f(3.0, 1.0, 5.0, "pulley ratio of a balance weight (assumed): its mass, "
                                             "T / (g ratio), moves 1/ratio of the wire end")
    contact_wire: WireProperties = _nested(WireProperties)
    messenger: WireProperties = _nested(_messenger)
    dropper: DropperProperties = _nested(DropperProperties)
    steady_arm: SteadyArm = _nested(SteadyArm)
    stitch: StitchWire = _nested(StitchWire)
    rayleigh_alpha_per_s: float = _f(0.0125, 0.0, 10.0, "mass-proportional damping (unverified)")
    rayleigh_beta_s: float = _f(1.0e-4, 0.0, 1.0e-2, "stiffness-proportional damping (unverified)")
    max_element_length_m: float = _f(0.22, 0.02, 10.0, "mesh: longest wire element (converged, docs/validation.md)")

    survey: "Survey" = field(default_factory=lambda: Survey())
    tension_sections: tuple = ()  # spans of each tension section, overlaps counted in both; (): one section
    overlap: Overlap = _nested(Overlap)

    @functools.cached_property
    def sections(self) -> tuple:
        """The tension sections, by x (one of the whole line without `tension_sections`)."""
        if not self.tension_sections:
            return (TensionSection(0, 0, self.spans),)
        out, first = [], 0
        for k, n in enumerate(self.tension_sections):
            out.append(TensionSection(k, first, first + int(n)))
            first += int(n) - self.overlap.spans
        return tuple(out)

    @property
    def overlaps(self) -> tuple:
        """(first support, last support) of every overlap, by x."""
        return tuple((b.first, a.last) for a, b in zip(self.sections[:-1], self.sections[1:]))

    @property
    def overlaps_m(self) -> tuple:
        """(x0, x1) of every overlap, m."""
        return tuple((self.support_x(i), self.support_x(j)) for i, j in self.overlaps)

    def section_catenary(self, k: int) -> "Catenary":
        """Section k alone, as a line of its own from x = 0 (its wires, its supports): its
        contact wire raised over the overlaps' outer spans (`overlap_raise`) and, at the
        overlaps' supports, separation/2 to either side of the line's stagger (the earlier
        section's to +y), so that both wires keep the zig-zag their steady arms hold."""
        return self._section_catenaries[k]

    @functools.cached_property
    def _section_catenaries(self) -> tuple:
        return tuple(self._section_alone(sec) for sec in self.sections)

    def _section_alone(self, sec: TensionSection) -> "Catenary":
        k = sec.index
        base = self.base_line
        x0 = base.support_x[sec.first]
        sup, drops = [], []
        for j in range(sec.first, sec.last + 1):
            raise_m, side = self.overlap_raise(k, j)
            y = base.support_stagger[j] + 0.5 * side * self.overlap.separation_m
            sup.append((base.support_x[j] - x0, base.support_height[j] + raise_m, y, base.support_encumbrance[j]))
        for span in range(sec.first + 1, sec.last + 1):
            r0, r1 = self.overlap_raise(k, span - 1)[0], self.overlap_raise(k, span)[0]
            xa, xb = base.support_x[span - 1], base.support_x[span]
            for x, z, _, _ in base.droppers[span - 1]:  # (x, height, on_stitch, section)
                t = (x - xa) / (xb - xa)
                drops.append((x - x0, z + (1 - t) * r0 + t * r1))
        return dataclasses.replace(self, survey=Survey(tuple(sup), tuple(drops)), spans=sec.last - sec.first,
                                   tension_sections=())

    def overlap_raise(self, k: int, support: int) -> tuple:
        """Section k's contact wire at support `support`: how far above the design it is raised
        and on which side of the track it is held (+1 outgoing, -1 incoming, 0: outside the
        overlaps). Over an overlap of n spans the incoming wire comes down from rise_m at the
        first support to the design at support n // 2, the outgoing one rises from the design at
        support ceil(n / 2) to rise_m at the last; between them both are at the design height."""
        sec, ov = self.sections[k], self.overlap
        n = ov.spans
        if k > 0 and support <= sec.first + n:  # incoming from section k - 1
            j, m0 = support - sec.first, n // 2
            return ov.rise_m * max(0.0, (m0 - j) / m0), -1
        if k < len(self.sections) - 1 and support >= sec.last - n:  # outgoing to section k + 1
            j, m1 = support - (sec.last - n), -(-n // 2)
            return ov.rise_m * max(0.0, (j - m1) / (n - m1)), 1
        return 0.0, 0

    @functools.cached_property
    def base_line(self) -> "Line":
        """The line as one tension section (`Line.single`): on a line of several, what the
        sections share."""
        return Line.single(self)

    @functools.cached_property
    def line(self) -> "Line":
        """The line span by span: the survey's where there is one, else generated from the uniform
        fields (spans, span_length_m, dropper_positions_m, dropper_presag_m, encumbrance_m,
        contact_wire_height_m, stagger_m)."""
        return Line.of(self)

    @property
    def length_m(self) -> float:
        return self.line.support_x[-1]

    def support_x(self, index: int) -> float:
        """x of support `index` (0 .. spans)."""
        return self.line.support_x[index]

    def support_height(self, index: int) -> float:
        """Design contact-wire height at support `index`."""
        return self.line.support_height[index]

    def stagger(self, support_index: int) -> float:
        return self.line.support_stagger[support_index]

    def encumbrance(self, support_index: int) -> float:
        """The messenger's height above the contact wire at support `support_index`."""
        return self.line.support_encumbrance[support_index]

    def span_length(self, span: int) -> float:
        """Length of span `span` (1-based): from support span - 1 to support span."""
        return self.line.support_x[span] - self.line.support_x[span - 1]

    def droppers_in(self, span: int) -> int:
        return len(self.line.droppers[span - 1])

    def dropper_x(self, span: int, index: int) -> float:
        """x of dropper `index` (1-based, by x) in span `span` (1-based)."""
        return self.line.droppers[span - 1][index - 1][0]

    def dropper_height(self, span: int, index: int) -> float:
        """Design contact-wire height at dropper `index` of span `span`."""
        return self.line.droppers[span - 1][index - 1][1]

    def on_stitch(self, span: int, index: int) -> bool:
        """Whether dropper `index` of span `span` hangs from a stitch wire."""
        return self.line.droppers[span - 1][index - 1][2]

    def chord_height(self, x_m: float) -> float:
        """The straight line between the design heights of the supports either side of x (the
        reference of a pre-sag); the end supports' heights beyond them."""
        return float(np.interp(x_m, self.line.support_x, self.line.support_height))

    def span_of(self, x_m: float) -> int:
        """The span (1-based) that holds x (the first or last beyond the line)."""
        return int(np.clip(np.searchsorted(self.line.support_x, x_m, side="right"), 1, self.spans))

    def span_lengths_in(self, x0_m: float, x1_m: float) -> tuple:
        """The distinct lengths (to the millimetre) of the spans that overlap x0 .. x1, by length."""
        sx = self.line.support_x
        return tuple(sorted({round(sx[k + 1] - sx[k], 3) for k in range(self.spans)
                             if sx[k + 1] > x0_m and sx[k] < x1_m}))

    @property
    def typical_span_m(self) -> float:
        """The median span length, the line's structural wavelength (the span on a uniform line)."""
        return float(np.median(np.diff(self.line.support_x)))

    @property
    def dropper_interval_m(self) -> float:
        """The typical distance between neighbouring droppers of a span (the median), a
        structural wavelength."""
        gaps = [b[0] - a[0] for span in self.line.droppers for a, b in zip(span[:-1], span[1:]) if a[3] == b[3]]
        return float(sorted(gaps)[len(gaps) // 2]) if gaps else self.typical_span_m


@dataclass(frozen=True)
class Pantograph:
    """Three-level lumped-mass pantograph: lower frame m1, upper frame m2, head m3."""

    lower_frame_mass_kg: float = _f(6.0, 0.1, 100.0)
    upper_frame_mass_kg: float = _f(9.0, 0.1, 100.0)
    head_mass_kg: float = _f(7.5, 0.1, 100.0)
    lower_frame_stiffness_N_per_m: float = _f(160.0, 0.0, 1e6, "k1, to the car body")
    upper_frame_stiffness_N_per_m: float = _f(15500.0, 1.0, 1e7, "k2")
    head_stiffness_N_per_m: float = _f(7000.0, 1.0, 1e7, "k3")
    lower_frame_damping_N_s_per_m: float = _f(100.0, 0.0, 1e5, "c1, the frame damper")
    upper_frame_damping_N_s_per_m: float = _f(0.0, 0.0, 1e5, "c2")
    head_damping_N_s_per_m: float = _f(0.0, 0.0, 1e5, "c3")
    contact_stiffness_N_per_m: float = _f(50000.0, 1e3, 1e7, "penalty spring, unilateral")
    static_force_N: float = _f(70.0, 0.0, 1000.0, "EN 50367 AC target: F = 0.00097 v^2 + 70 (v in km/h)")
    aero_force_N_s2_per_m2: float = _f(0.00097 * 3.6**2, 0.0, 1.0)
    frame_spring_rest: str = _choice("static_contact", ("static_contact", "design_height"),
                                     "where k1 is unloaded: at the static contact (working height), so the set "
                                     "force is the mean contact force; or with the head at the design height")

    def set_force_N(self, speed_m_s: float) -> float:
        return self.aero_force_N_s2_per_m2 * speed_m_s**2 + self.static_force_N


@dataclass(frozen=True)
class TrailingPantograph:
    """A further pantograph of the train, `distance_m` behind the leading one, with its own data."""

    distance_m: float = _f(200.0, 5.0, 1000.0, "behind the leading pantograph")
    pantograph: Pantograph = _nested(Pantograph)


MAX_PANTOGRAPHS = 4  # on one train (kernels/resident.py sizes its shared memory for as many)


@dataclass(frozen=True)
class Model:
    name: str = "en50318"
    catenary: Catenary = _nested(Catenary)
    pantograph: Pantograph = _nested(Pantograph)  # the leading one
    trailing_pantographs: tuple = ()  # of TrailingPantograph, nearest first

    def __post_init__(self):
        validate(self)

    def with_spans(self, spans: int) -> "Model":
        """The first `spans` spans of the line (all of a uniform line's spans are alike)."""
        c = self.catenary
        if c.tension_sections and int(spans) != c.spans:
            raise ModelError(f"spans {spans} is out of range: a line of tension sections keeps its {c.spans} spans",
                             field="spans")
        survey = c.survey
        if survey.present:
            end = survey.supports[int(spans)][0] if spans < len(survey.supports) else math.inf
            survey = Survey(survey.supports[:int(spans) + 1], tuple(d for d in survey.droppers if d[0] < end))
        return dataclasses.replace(self, catenary=dataclasses.replace(c, spans=int(spans), survey=survey))

    def with_element_length(self, max_element_length_m: float) -> "Model":
        """The same line on another mesh (`Catenary.max_element_length_m`)."""
        return dataclasses.replace(self, catenary=dataclasses.replace(self.catenary,
                                                                      max_element_length_m=max_element_length_m))

    def with_bending(self, contact_wire_N_m2: float, messenger_N_m2: float) -> "Model":
        """The same line with these bending stiffnesses (0 and 0: pure cables, the paper's element)."""
        c = self.catenary
        return dataclasses.replace(self, catenary=dataclasses.replace(
            c, contact_wire=dataclasses.replace(c.contact_wire, bending_stiffness_N_m2=contact_wire_N_m2),
            messenger=dataclasses.replace(c.messenger, bending_stiffness_N_m2=messenger_N_m2)))

    def with_train(self, pantographs: int, spacing_m: float) -> "Model":
        """`pantographs` alike at `spacing_m` from each other (the leading one's data for all)."""
        if isinstance(pantographs, bool) or not isinstance(pantographs, int) or not 1 <= pantographs <= MAX_PANTOGRAPHS:
            raise OptionError(f"pantographs {pantographs!r} is out of range: allowed 1 .. {MAX_PANTOGRAPHS}",
                              field="pantographs")
        lo, hi = next(f for f in dataclasses.fields(TrailingPantograph) if f.name == "distance_m").metadata["range"]
        if pantographs > 1 and not (isinstance(spacing_m, (int, float)) and lo <= spacing_m * (pantographs - 1) <= hi
                                    and spacing_m >= lo):
            raise OptionError(f"spacing_m {spacing_m!r} m is out of range: allowed {lo:g} .. "
                              f"{hi / (pantographs - 1):g} m for {pantographs} pantographs (the last at most "
                              f"{hi:g} m behind the leading one)", field="spacing_m")
        trailing = tuple(TrailingPantograph(k * spacing_m, self.pantograph) for k in range(1, pantographs))
        return dataclasses.replace(self, trailing_pantographs=trailing)

    @property
    def train(self) -> tuple:
        """(distance behind the leading pantograph, m; Pantograph) of every pantograph, leading first."""
        return ((0.0, self.pantograph),) + tuple((t.distance_m, t.pantograph) for t in self.trailing_pantographs)

    @property
    def pantographs(self) -> tuple:
        """Every pantograph of the train, leading first."""
        return tuple(p for _, p in self.train)

    @property
    def distances_m(self) -> tuple:
        """Every pantograph's distance behind the leading one, m (leading first: 0)."""
        return tuple(d for d, _ in self.train)

    @property
    def train_length_m(self) -> float:
        return self.train[-1][0]


def validate(obj, path: str = "") -> None:
    """Check every field of a (nested) description against its range; raise ModelError."""
    for fld in dataclasses.fields(obj):
        name = f"{path}{fld.name}"
        value = getattr(obj, fld.name)
        if dataclasses.is_dataclass(value):
            validate(value, name + ".")
            continue
        choices = fld.metadata.get("choices")
        if choices is not None:
            _validate_choice(name, value, choices, isinstance(fld.default, tuple) and len(fld.default))
            continue
        if fld.metadata.get("flag") and not isinstance(value, bool):
            raise ModelError(f"{name} = {value!r} must be true or false")
        rng = fld.metadata.get("range")
        if rng is not None:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ModelError(f"{name} = {value!r} is not a finite number (allowed {rng[0]} .. {rng[1]})")
            if fld.type in ("int", int) and int(value) != value:
                raise ModelError(f"{name} = {value!r} must be an integer in {rng[0]} .. {rng[1]}")
            if not rng[0] <= value <= rng[1]:
                raise ModelError(f"{name} = {value!r} is out of range: allowed {rng[0]} .. {rng[1]}")
    if isinstance(obj, Catenary):
        _validate_droppers(obj, path)
    if isinstance(obj, Model):
        _validate_train(obj.trailing_pantographs)


def _validate_train(trailing) -> None:
    if not isinstance(trailing, tuple) or not all(isinstance(t, TrailingPantograph) for t in trailing):
        raise ModelError("trailing_pantographs must be a list of tables (distance_m and the pantograph's fields)")
    if len(trailing) > MAX_PANTOGRAPHS - 1:
        raise ModelError(f"trailing_pantographs holds {len(trailing)} pantographs: allowed 0 .. {MAX_PANTOGRAPHS - 1} "
                         f"(a train of up to {MAX_PANTOGRAPHS})")
    prev = 0.0
    for i, t in enumerate(trailing):
        validate(t, f"trailing_pantographs[{i}].")
        if not t.distance_m > prev:
            raise ModelError(f"trailing_pantographs[{i}].distance_m = {t.distance_m!r} must increase from "
                             f"pantograph to pantograph (> {prev:g} m)")
        prev = t.distance_m


def _validate_choice(name: str, value, choices, count: int) -> None:
    allowed = " or ".join(repr(c) for c in choices)
    if count:
        if not (isinstance(value, tuple) and len(value) == count and all(v in choices for v in value)):
            raise ModelError(f"{name} = {value!r} must be a list of {count} values, each {allowed}")
    elif value not in choices:
        raise ModelError(f"{name} = {value!r} is not allowed: {allowed}")


def _positions_and_sags(where: str, positions: str, pos, sags: str, sag, upper: str, hi: float, why: str = "") -> None:
    """Positions increasing strictly within (0, hi) and a pre-sag (-0.5 .. 0.5 m) for each."""
    if len(pos) < 1 or len(pos) != len(sag):
        raise ModelError(f"{where}{positions} and {where}{sags} must have the same length >= 1 "
                         f"(got {len(pos)} and {len(sag)})")
    prev = 0.0
    for i, x in enumerate(pos):
        if not (isinstance(x, (int, float)) and prev < x < hi):
            raise ModelError(f"{where}{positions}[{i}] = {x!r} must increase strictly within (0, {upper} = {hi:g})"
                             f"{why}")
        prev = x
    for i, z in enumerate(sag):
        if not (isinstance(z, (int, float)) and -0.5 <= z <= 0.5):
            raise ModelError(f"{where}{sags}[{i}] = {z!r} is out of range: allowed -0.5 .. 0.5 m")


def _validate_droppers(c: Catenary, path: str) -> None:
    pos = c.dropper_positions_m
    _positions_and_sags(path, "dropper_positions_m", pos, "dropper_presag_m", c.dropper_presag_m, "span_length_m",
                        c.span_length_m)
    if c.tension_sections:
        _validate_sections(c, path)
    if c.survey.present:
        check_survey(c.survey.supports, c.survey.droppers,
                     lambda kind, i: f"{path}survey.{kind}s[{i}]")
        if c.spans != c.survey.spans:
            raise ModelError(f"{path}spans = {c.spans} disagrees with the survey's {c.survey.spans} "
                             f"spans: leave spans out where a survey gives the line")
    st = c.stitch
    if not st.present:
        return
    p = f"{path}stitch."
    half = 0.5 * st.length_m
    shortest = min(c.span_length(k) for k in range(1, c.spans + 1))
    if not half < min(0.5 * shortest, c.anchor_offset_m):
        raise ModelError(f"{p}length_m = {st.length_m!r} is out of range: allowed 0 (none) or up to "
                         f"{2 * min(0.5 * shortest, c.anchor_offset_m):g} m (shorter than its span, "
                         f"the shortest {shortest:g} m, and its half within anchor_offset_m = "
                         f"{c.anchor_offset_m:g})")
    _positions_and_sags(p, "dropper_offsets_m", st.dropper_offsets_m, "dropper_presag_m", st.dropper_presag_m,
                        "length_m/2", half, " m: a stitch dropper hangs from its stitch wire")
    for i, x in enumerate([] if c.survey.present else pos):  # a surveyed dropper in reach hangs from the stitch wire
        if not half < x < c.span_length_m - half:
            raise ModelError(f"{path}dropper_positions_m[{i}] = {x!r} lies under a stitch wire (it reaches "
                             f"{half:g} m from each support): allowed {half:g} .. {c.span_length_m - half:g} m, "
                             f"or make it a stitch dropper (stitch.dropper_offsets_m)")


def _stitched() -> Model:
    """A 10-span stitched catenary like en50318 (the same wires, tensions, spans and supports)
    with an 18 m stitch wire at every support: every value of the stitch assumed (docs/model.md),
    typical of a 250-300 km/h stitched line."""
    stitch = StitchWire(length_m=18.0, tension_N=3500.0, linear_mass_kg_per_m=0.31, axial_rigidity_N=3.85e6,
                        bending_stiffness_N_m2=33.0, clamp_kg=0.2, dropper_offsets_m=(2.5, 7.0),
                        dropper_presag_m=(0.0, 0.0))
    own = (11.0, 17.6, 24.2, 30.8, 37.4, 44.0)
    return Model(name="stitched", catenary=Catenary(spans=10, stitch=stitch, dropper_positions_m=own,
                                                    dropper_presag_m=(0.0,) * len(own)))


def _validate_sections(c: Catenary, path: str) -> None:
    secs, n = c.tension_sections, c.overlap.spans
    p = f"{path}tension_sections"
    if len(secs) < 2 or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in secs):
        raise ModelError(f"{p} = {list(secs)!r} must list the spans of 2 or more tension sections (whole numbers, "
                         f"overlaps counted in both), or be empty (one section)")
    for k, s in enumerate(secs):
        need = (n + 1) if k in (0, len(secs) - 1) else (2 * n + 1)
        if s < need:
            raise ModelError(f"{p}[{k}] = {s} spans is shorter than its overlap{'s' if need > n + 1 else ''} of "
                             f"{path}overlap.spans = {n}: allowed at least {need} (a plain span besides)")
    total = sum(secs) - (len(secs) - 1) * n
    if total != c.spans:
        raise ModelError(f"{p} = {list(secs)!r} covers {total} spans (overlaps of {n} counted once), the line "
                         f"{c.spans}: they must agree")


def _line3km() -> Model:
    """Three tension sections of mixed spans (45-65 m, 3.0 km) joined by two 3-span overlaps,
    from the synthetic survey shipped in the package (oclwarp/data/line3km.csv, made by
    scripts/make_line3km.py: not a real line); en50318's wires and the rest."""
    from importlib.resources import files

    survey = read_survey_csv(files("oclwarp.data") / "line3km.csv")
    return Model(name="line3km", catenary=Catenary(survey=survey, spans=survey.spans,
                                                    tension_sections=(21, 22, 18), overlap=Overlap(spans=3)))


PRESETS = {
    "en50318": lambda: Model(name="en50318", catenary=Catenary(spans=10)),
    "line3km": _line3km,
    "stitched": _stitched,
    "seed18": lambda: Model(name="seed18", catenary=Catenary(spans=18)).with_bending(0.0, 0.0),  # the paper's cables
}


def _from_dict(cls, data: dict, path: str):
    if not isinstance(data, dict):
        raise ModelError(f"{path.rstrip('.') or 'model'} must be a table")
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(names)
    if unknown:
        raise ModelError(f"unknown field(s) {', '.join(sorted(path + u for u in unknown))}; "
                         f"allowed: {', '.join(sorted(names))}")
    kwargs = {}
    if cls is Survey:
        for key, value in data.items():
            if not isinstance(value, list):
                raise ModelError(f"{path}{key} must be a list of rows")
            kwargs[key] = tuple(tuple(r) if isinstance(r, list) else r for r in value)
        return Survey(**kwargs)
    for key, value in data.items():
        fld = names[key]
        if cls is Model and key == "trailing_pantographs":
            kwargs[key] = _trailing_from_list(value, data.get("pantograph", {}))
            continue
        default = fld.default_factory() if fld.default_factory is not dataclasses.MISSING else fld.default
        if dataclasses.is_dataclass(default):
            kwargs[key] = _from_dict(type(default), value, f"{path}{key}.")
        elif isinstance(default, tuple):
            if not isinstance(value, list):
                raise ModelError(f"{path}{key} must be a list")
            if not all(isinstance(v, (int, float, str)) and not isinstance(v, bool) for v in value):
                raise ModelError(f"{path}{key} = {value!r}: each entry must be a number or a name")
            kwargs[key] = tuple(value)
        elif fld.type in ("int", int) and isinstance(value, float) and value.is_integer():
            kwargs[key] = int(value)  # spans = 4.0 is 4
        else:
            kwargs[key] = value
    if cls is Catenary and "survey" in kwargs and kwargs["survey"].present and "spans" not in kwargs:
        kwargs["spans"] = kwargs["survey"].spans  # the survey gives the line
    if cls is Model:
        name = kwargs.get("name", "model")
        if (not isinstance(name, str) or not name.strip() or len(name) > 200
                or any(unicodedata.category(ch)[0] == "C" for ch in name)):
            raise ModelError(f"name = {name!r} must be a non-empty string of up to 200 printable characters",
                             field="model")
        return Model(**kwargs)
    obj = cls(**kwargs)
    validate(obj, path)
    return obj


def _trailing_from_list(value, leading: dict) -> tuple:
    """[[trailing_pantographs]] tables: distance_m, and a [trailing_pantographs.pantograph] table
    whose missing fields are the leading pantograph's."""
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise ModelError("trailing_pantographs must be a list of tables ([[trailing_pantographs]] with distance_m)")
    out = []
    for i, entry in enumerate(value):
        path = f"trailing_pantographs[{i}]."
        unknown = set(entry) - {"distance_m", "pantograph"}
        if unknown:
            raise ModelError(f"unknown field(s) {', '.join(sorted(path + u for u in unknown))}; "
                             f"allowed: distance_m, pantograph")
        if "distance_m" not in entry:
            raise ModelError(f"{path}distance_m is missing: the distance behind the leading pantograph, m")
        panto = entry.get("pantograph", {})
        if not isinstance(panto, dict) or not isinstance(leading, dict):
            raise ModelError(f"{path}pantograph must be a table")
        p = _from_dict(Pantograph, {**leading, **panto}, path + "pantograph.")
        t = TrailingPantograph(entry["distance_m"], p)
        validate(t, path)
        out.append(t)
    return tuple(out)


def model_from_dict(data: dict) -> Model:
    return _from_dict(Model, data, "")


def model_to_dict(obj) -> dict:
    return dataclasses.asdict(obj)


def load_model(name_or_path: str, spans: int | None = None) -> Model:
    """A built-in preset by name or a description from a TOML file; `spans` overrides."""
    if name_or_path in PRESETS:
        model = PRESETS[name_or_path]()
    elif Path(name_or_path).suffix == ".csv" and Path(name_or_path).is_file():
        survey = read_survey_csv(name_or_path)  # the line as surveyed, en50318's wires and the rest
        model = Model(name=Path(name_or_path).stem or "survey",
                      catenary=Catenary(survey=survey, spans=survey.spans))
    else:
        path = Path(name_or_path)
        if path.suffix != ".toml" or not path.is_file():
            raise OptionError(f"model {name_or_path!r}: not a preset ({', '.join(PRESETS)}) "
                              f"nor an existing .toml or survey .csv file", field="model")
        try:
            text = path.read_text(encoding="utf-8-sig")  # a byte-order mark is no error
            data = tomllib.loads(text)
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise InputFileError(f"model {path}: not a valid TOML model description ({exc})", field="model") from None
        except OSError as exc:
            raise InputFileError(f"model {path}: cannot be read ({exc.strerror})", field="model") from None
        if not data:
            raise InputFileError(f"model {path}: the file describes nothing (no table, no field); give the "
                                 f"fields that differ from the defaults, or a preset's name ({', '.join(PRESETS)})",
                                 field="model")
        model = model_from_dict(data)
    if spans is not None:
        lo, hi = next(f for f in dataclasses.fields(Catenary) if f.name == "spans").metadata["range"]
        if isinstance(spans, bool) or not isinstance(spans, int) or not lo <= spans <= hi:
            raise ModelError(f"spans {spans!r} is out of range: allowed {lo} .. {hi}", field="spans")
        model = model.with_spans(spans)
    return model


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def model_to_toml(model: Model) -> str:
    lines: list[str] = []

    def emit(table: dict, prefix: str, header: str = "[{}]"):
        is_tables = lambda v: isinstance(v, (list, tuple)) and v and all(isinstance(x, dict) for x in v)  # noqa: E731
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict) and not is_tables(v)
                   and not (k == "trailing_pantographs" and not v)}
        if prefix:
            lines.append("\n" + header.format(prefix))
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
        for k, v in table.items():
            if isinstance(v, dict):
                emit(v, f"{prefix}.{k}" if prefix else k)
            elif is_tables(v):
                for entry in v:  # an array of tables: [[name]] and its sub-tables
                    emit(entry, f"{prefix}.{k}" if prefix else k, "[[{}]]")

    emit(model_to_dict(model), "")
    return "\n".join(lines).lstrip() + "\n"


def save_model(model: Model, path: str | Path) -> None:
    from .io import atomic_write_text

    atomic_write_text(Path(path), model_to_toml(model))


@dataclass(frozen=True)
class Defect:
    """A local dropper defect: the contact-wire point of dropper `dropper` in span `span`
    (both 1-based) sits dz_m off its design height (negative: lower, more sag)."""

    span: int
    dropper: int
    dz_m: float

    @classmethod
    def parse(cls, text: str) -> "Defect":
        parts = text.split(":")
        try:
            span, dropper, dz_mm = int(parts[0]), int(parts[1]), float(parts[2])
            if len(parts) != 3:
                raise ValueError
        except (ValueError, IndexError):
            raise ModelError(f"defect {text!r}: expected SPAN:DROPPER:DZ_MM, e.g. 10:9:-5", field="defect") from None
        return cls(span, dropper, dz_mm / 1000.0)

    @staticmethod
    def check_all(defects, catenary: Catenary) -> None:
        """Every defect on the line, and at most one on each dropper."""
        seen = {}
        for d in defects:
            d.check(catenary)
            other = seen.setdefault((d.span, d.dropper), d)
            if other is not d:
                raise ModelError(f"two defects on dropper {d.dropper} of span {d.span} (dz {other.dz_m * 1e3:g} and "
                                 f"{d.dz_m * 1e3:g} mm): give one defect per dropper")

    def check(self, catenary: Catenary) -> None:
        n = catenary.droppers_in(self.span) if 1 <= self.span <= catenary.spans else 0
        if not 1 <= self.span <= catenary.spans:
            raise ModelError(f"defect span = {self.span} is out of range: allowed 1 .. {catenary.spans}")
        if not 1 <= self.dropper <= n:
            raise ModelError(f"defect dropper = {self.dropper} is out of range: allowed 1 .. {n}")
        if not (math.isfinite(self.dz_m) and abs(self.dz_m) <= 0.1):
            raise ModelError(f"defect dz_mm = {self.dz_m * 1e3:g} is out of range: allowed -100 .. 100")
