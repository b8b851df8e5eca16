"""Procedural object families: one seeded generator per category of the paper's object sets.

ShapeNet cannot be shipped or fetched here, so each category of the paper is a
parametric family whose parameters are drawn from seeded ranges chosen to cover real
intra-category variety. Every generator returns a watertight mesh in metres, in the object
frame of :mod:`vbes.objects.model` (resting on z = 0, centred in x-y, up = +z), plus the
parameters it drew. Shapes that matter for manipulation are real: bowls, mugs, baskets and
caps are hollow, plates are flat, bottles have narrow necks, knives are long and thin.

Base sizes (largest extent) are ~7-25 cm; configurations then scale by U(0.8, 1.5), which
lands in the authors' ~9-35 cm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from vbes.objects import household as hh
from vbes.objects import shapes as sh
from vbes.objects.shapes import Generator, Params


@dataclass(frozen=True)
class Family:
    """A category: its generator, colour range and the rest poses it is placed in."""

    name: str
    generate: Generator
    rgba: tuple[float, float, float]
    """Base colour; instances vary its brightness and hue. Kept away from the white table so
    that objects stand out in RGB as well as in depth."""
    tilted: bool = False
    """Also placed lying on its side in configurations (the authors' tilted bus and bottle)."""


# -------------------------------------------------------------------------- families
def can(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Cylinder with bevelled rims: soda can, food tin, tall energy drink."""
    p = {"radius": sh.u(rng, 0.022, 0.045), "height": sh.u(rng, 0.06, 0.16), "bevel": sh.u(rng, 0.002, 0.008)}
    r, h, b = p["radius"], p["height"], p["bevel"]
    return sh.revolve([(0, 0), (r - b, 0), (r, b), (r, h - b), (r - b, h), (0, h)]), p


def bottle(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Body, shoulder (straight or rounded), narrow neck and a lip."""
    p = {
        "body_radius": sh.u(rng, 0.022, 0.045),
        "body_height": sh.u(rng, 0.07, 0.16),
        "shoulder_height": sh.u(rng, 0.015, 0.05),
        "neck_radius": sh.u(rng, 0.008, 0.015),
        "neck_length": sh.u(rng, 0.015, 0.05),
        "round_shoulder": float(rng.integers(2)),
    }
    rb, hb, hs = p["body_radius"], p["body_height"], p["shoulder_height"]
    rn, ln = p["neck_radius"], p["neck_length"]
    top = hb + hs + ln
    outline = [(rb, 0.004), (rb, hb), (rn, hb + hs), (rn, top - 0.004)]
    if p["round_shoulder"]:
        outline = sh.smooth_profile(outline)
    prof = [(0, 0), (rb - 0.004, 0), *outline, (rn + 0.002, top - 0.004), (rn + 0.002, top), (0, top)]
    return sh.revolve(prof), p


def bowl(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Hollow bowl on a foot ring; the wall curves from conical to round."""
    p = {
        "rim_radius": sh.u(rng, 0.055, 0.10),
        "depth": sh.u(rng, 0.035, 0.075),
        "wall": sh.u(rng, 0.004, 0.008),
        "foot_fraction": sh.u(rng, 0.35, 0.6),
        "curvature": sh.u(rng, 0.4, 1.0),
    }
    R, d, t, f, k = p["rim_radius"], p["depth"], p["wall"], p["foot_fraction"], p["curvature"]
    rf = R * f
    # outer wall: radius grows from the foot to the rim along r = rf + (R - rf) * s**k
    s = np.linspace(0, 1, 12)
    outer = [(rf + (R - rf) * si**k, t + (d - t) * si) for si in s]
    inner = [(max(r - t, 0.0), z + t) for r, z in outer[::-1] if z + t <= d]
    prof = [(0, 0), (rf, 0), *outer, *inner, (0, 2 * t)]
    return sh.revolve(prof), p


def plate(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Flat plate on a foot ring: a shallow well and a flared rim, a few centimetres high."""
    p = {
        "radius": sh.u(rng, 0.07, 0.12),
        "rim_height": sh.u(rng, 0.012, 0.025),
        "thickness": sh.u(rng, 0.003, 0.006),
        "well_fraction": sh.u(rng, 0.55, 0.75),
        "foot_height": sh.u(rng, 0.006, 0.014),
        "foot_fraction": sh.u(rng, 0.4, 0.55),
    }
    R, h, t, w = p["radius"], p["rim_height"], p["thickness"], p["well_fraction"]
    f, rf = p["foot_height"], R * p["foot_fraction"]
    rw = R * w
    prof = [
        (0, f),
        (rf - 0.006, f),
        (rf - 0.004, 0),
        (rf, 0),
        (rw, f),
        (R, f + h),
        (R - t, f + h),
        (rw - t / 2, f + 2 * t),
        (0, f + 2 * t),
    ]
    return sh.revolve(prof), p


def mug(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Hollow cylindrical cup with a D-shaped handle on the side."""
    p = {
        "radius": sh.u(rng, 0.028, 0.045),
        "height": sh.u(rng, 0.07, 0.115),
        "wall": sh.u(rng, 0.004, 0.007),
        "handle_span": sh.u(rng, 0.45, 0.75),
        "handle_reach": sh.u(rng, 0.015, 0.03),
        "handle_thickness": sh.u(rng, 0.005, 0.008),
        "handle_center": sh.u(rng, 0.45, 0.6),
    }
    r, h, t = p["radius"], p["height"], p["wall"]
    cup = sh.revolve([(0, 0), (r, 0), (r, h), (r - t, h), (r - t, t * 1.5), (0, t * 1.5)])
    span = p["handle_span"] * h / 2  # half height of the handle along the cup
    reach = p["handle_reach"]
    zc = h * p["handle_center"]
    handle = sh.side_handle(span, reach, p["handle_thickness"], r - t / 2, zc, inset=t, keep_height=h * 2)
    return sh.union([cup, handle]), p


def basket(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Open rectangular basket, walls flaring outwards, optionally with an arched handle."""
    p = {
        "length": sh.u(rng, 0.11, 0.22),
        "width": sh.u(rng, 0.08, 0.15),
        "height": sh.u(rng, 0.045, 0.10),
        "wall": sh.u(rng, 0.005, 0.008),
        "flare": sh.u(rng, 1.0, 1.2),
        "handle": float(rng.random() < 0.6),
        "handle_height": sh.u(rng, 0.04, 0.08),
    }
    L, W, H, t, fl = p["length"], p["width"], p["height"], p["wall"], p["flare"]

    def frustum(bottom: tuple[float, float], top: tuple[float, float], z0: float, z1: float) -> trimesh.Trimesh:
        corners = [(sx / 2, sy / 2) for sx in (-1, 1) for sy in (-1, 1)]
        pts = [[cx * bottom[0], cy * bottom[1], z0] for cx, cy in corners]
        pts += [[cx * top[0], cy * top[1], z1] for cx, cy in corners]
        return trimesh.Trimesh(pts).convex_hull

    outer = frustum((L, W), (L * fl, W * fl), 0.0, H)
    inner = frustum((L - 2 * t, W - 2 * t), (L * fl - 2 * t, W * fl - 2 * t), t, H + 0.01)
    shell = trimesh.boolean.difference([outer, inner], engine="manifold")
    if not p["handle"]:
        return shell, p
    wy = W * fl / 2 - t / 2
    arch = trimesh.creation.torus(major_radius=1.0, minor_radius=t * 0.7 / wy, major_sections=48, minor_sections=10)
    arch.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
    arch.apply_scale([wy, wy, p["handle_height"]])
    arch.apply_translation([0, 0, H - t])
    keep = sh.box((0.05, W * fl + 0.02, p["handle_height"] + 0.02), (0, 0, H - t + (p["handle_height"] + 0.02) / 2))
    arch = trimesh.boolean.intersection([arch, keep], engine="manifold")
    return sh.union([shell, arch]), p


def cap(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Baseball cap: a hollow dome crown and a flat curved brim."""
    p = {
        "radius": sh.u(rng, 0.06, 0.09),
        "crown_ratio": sh.u(rng, 0.55, 0.85),
        "shell": sh.u(rng, 0.004, 0.007),
        "brim_length": sh.u(rng, 0.045, 0.08),
        "brim_width": sh.u(rng, 0.8, 1.0),
    }
    R, hr, t = p["radius"], p["crown_ratio"], p["shell"]
    a = np.linspace(0, math.pi / 2, 10)
    outer = [(R * math.cos(x), R * hr * math.sin(x)) for x in a]
    inner = [((R - t) * math.cos(x), (R * hr - t) * math.sin(x)) for x in a[::-1]]
    crown = sh.revolve([(R - t, 0.0), *outer[:-1], (0, R * hr), (0, R * hr - t), *inner[1:]])
    # brim: a half-ellipse slab in front (+x), t thick, lying on the table plane
    brim = trimesh.creation.cylinder(radius=1.0, height=t, sections=sh.SECTIONS)
    brim.apply_scale([R * 0.3 + p["brim_length"], R * p["brim_width"], 1.0])
    brim.apply_translation([R * 0.7, 0, t / 2])
    keep = sh.box((p["brim_length"] + R, 2 * R, 0.05), (R * 0.7 + (p["brim_length"] + R) / 2 - 0.002, 0, 0))
    brim = trimesh.boolean.intersection([brim, keep], engine="manifold")
    return sh.union([crown, brim]), p


def _vehicle(rng: np.random.Generator, bus: bool) -> tuple[trimesh.Trimesh, Params]:
    if bus:
        L = sh.u(rng, 0.14, 0.24)
        p = {"length": L, "width": L * sh.u(rng, 0.3, 0.4), "height": L * sh.u(rng, 0.35, 0.5)}
        p.update(
            wheel_radius=L * sh.u(rng, 0.07, 0.11), cabin_length=1.0, cabin_height=0.0, axles=float(rng.integers(2, 4))
        )
    else:
        L = sh.u(rng, 0.09, 0.2)
        p = {"length": L, "width": L * sh.u(rng, 0.4, 0.52), "height": L * sh.u(rng, 0.14, 0.22)}
        p.update(
            wheel_radius=L * sh.u(rng, 0.1, 0.15),
            cabin_length=sh.u(rng, 0.4, 0.65),
            cabin_height=L * sh.u(rng, 0.1, 0.17),
            cabin_offset=sh.u(rng, -0.15, 0.1),
            axles=2.0,
        )
    L, W, H, rw = p["length"], p["width"], p["height"], p["wheel_radius"]
    clearance = rw * 0.6
    parts = [sh.box((L, W, H), (0, 0, clearance + H / 2))]
    if not bus:
        cl, ch = L * p["cabin_length"], p["cabin_height"]
        x0 = p["cabin_offset"] * L
        z0 = clearance + H
        base = [[x0 + sx * cl / 2, sy * W * 0.45, z0 - 0.002] for sx in (-1, 1) for sy in (-1, 1)]
        roof = [[x0 + sx * cl * 0.3, sy * W * 0.4, z0 + ch] for sx in (-1, 1) for sy in (-1, 1)]
        parts.append(trimesh.Trimesh(base + roof).convex_hull)
    axles = int(p["axles"])
    xs = np.linspace(-L / 2 + rw * 1.3, L / 2 - rw * 1.3, axles)
    wheel_width = W * 0.18
    for x in xs:
        for sy in (-1, 1):
            parts.append(sh.cylinder(rw, wheel_width, (float(x), sy * (W / 2 - wheel_width * 0.3), rw), axis="y"))
    return sh.union(parts), p


def car(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Toy car: low body, a tapered cabin, four wheels (clear space under the body)."""
    return _vehicle(rng, bus=False)


def bus(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Toy bus: a tall full-length box on four or six wheels."""
    return _vehicle(rng, bus=True)


def camera(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Camera: a body, a lens barrel in front, a viewfinder hump and a grip."""
    p = {
        "width": sh.u(rng, 0.08, 0.14),
        "height": sh.u(rng, 0.05, 0.08),
        "depth": sh.u(rng, 0.03, 0.05),
        "lens_radius": sh.u(rng, 0.015, 0.03),
        "lens_length": sh.u(rng, 0.015, 0.06),
        "hump": sh.u(rng, 0.0, 1.0),
    }
    w, h, d = p["width"], p["height"], p["depth"]
    rl = min(p["lens_radius"], h / 2 - 0.004)
    parts = [
        sh.box((d, w, h), (0, 0, h / 2)),
        sh.cylinder(rl, p["lens_length"], (d / 2 + p["lens_length"] / 2 - 0.002, 0, h / 2), axis="x"),
        sh.box((d * 1.2, w * 0.18, h * 0.9), (0.1 * d, -w / 2 + w * 0.09, h * 0.45)),  # grip
    ]
    if p["hump"] > 0.3:
        hw, hh = w * 0.3, h * 0.25 * p["hump"]
        base = [[sx * d / 2, sy * hw / 2, h - 0.002] for sx in (-1, 1) for sy in (-1, 1)]
        top = [[sx * d / 3, sy * hw / 4, h + hh] for sx in (-1, 1) for sy in (-1, 1)]
        parts.append(trimesh.Trimesh(base + top).convex_hull)
    return sh.union(parts), p


def earphone(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Over-ear headphones lying flat: an arched headband joining two ear cups."""
    p = {
        "band_radius": sh.u(rng, 0.055, 0.085),
        "band_thickness": sh.u(rng, 0.005, 0.009),
        "cup_radius": sh.u(rng, 0.022, 0.038),
        "cup_thickness": sh.u(rng, 0.014, 0.028),
        "opening": sh.u(rng, 0.0, 0.35),
    }
    Rb, tb, rc, tc = p["band_radius"], p["band_thickness"], p["cup_radius"], p["cup_thickness"]
    # band: the upper (y > -Rb * opening) part of a torus lying in the x-y plane
    z = tc / 2
    band = trimesh.creation.torus(major_radius=Rb, minor_radius=tb, major_sections=48, minor_sections=10)
    band.apply_translation([0, 0, z])
    y_cut = -Rb * p["opening"]
    band = trimesh.boolean.intersection([band, sh.box((3 * Rb, 2 * Rb, 0.1), (0, y_cut + Rb, z))], engine="manifold")
    end_x = math.sqrt(max(Rb**2 - y_cut**2, 1e-8))
    cups = [sh.cylinder(rc, tc, (sx * end_x, y_cut, tc / 2)) for sx in (-1, 1)]
    return sh.union([band, *cups]), p


def keyboard(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Keyboard: a thin wedge (higher at the back) with rows of keys on top."""
    p = {
        "length": sh.u(rng, 0.16, 0.26),
        "depth": sh.u(rng, 0.055, 0.11),
        "front_height": sh.u(rng, 0.008, 0.014),
        "back_height": sh.u(rng, 0.014, 0.025),
        "rows": float(rng.integers(3, 6)),
    }
    L, D, hf, hb = p["length"], p["depth"], p["front_height"], p["back_height"]
    pts = [[sx * L / 2, y, z] for sx in (-1, 1) for y, z in ((-D / 2, 0), (D / 2, 0), (-D / 2, hf), (D / 2, hb))]
    parts = [trimesh.Trimesh(pts).convex_hull]
    rows = int(p["rows"])
    pitch = D * 0.85 / rows
    for i in range(rows):
        y = -D * 0.425 + pitch * (i + 0.5)
        ztop = hf + (hb - hf) * (y + D / 2) / D
        parts.append(sh.box((L * 0.9, pitch * 0.7, 0.006), (0, y, ztop + 0.001)))
    return sh.union(parts), p


def knife(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Knife lying flat: a thin tapered blade and a thicker handle, long along x."""
    p = {
        "blade_length": sh.u(rng, 0.08, 0.15),
        "blade_width": sh.u(rng, 0.014, 0.03),
        "blade_thickness": sh.u(rng, 0.002, 0.004),
        "handle_length": sh.u(rng, 0.06, 0.1),
        "handle_width": sh.u(rng, 0.014, 0.024),
        "handle_thickness": sh.u(rng, 0.01, 0.018),
    }
    bl, bw, bt = p["blade_length"], p["blade_width"], p["blade_thickness"]
    hl, hw, ht = p["handle_length"], p["handle_width"], p["handle_thickness"]
    outline = [(0, -bw / 2), (bl * 0.75, -bw / 2), (bl, bw / 2), (0, bw / 2)]
    blade = trimesh.Trimesh([[x, y, z] for x, y in outline for z in (0.0, bt)]).convex_hull
    handle = sh.box((hl, hw, ht), (-hl / 2 + 0.004, 0, ht / 2))
    return sh.union([blade, handle]), p


#: The paper's categories (grasp: bottle, bowl, bus, can, car, plate; push: the twelve of
#: PUSH_CATEGORIES in vbes.objects.catalogue).
PAPER_FAMILIES: tuple[Family, ...] = (
    Family("basket", basket, (0.62, 0.45, 0.25)),
    Family("bowl", bowl, (0.85, 0.5, 0.3)),
    Family("bottle", bottle, (0.2, 0.55, 0.35), tilted=True),
    Family("bus", bus, (0.95, 0.75, 0.1), tilted=True),
    Family("camera", camera, (0.2, 0.2, 0.22)),
    Family("can", can, (0.8, 0.15, 0.15)),
    Family("cap", cap, (0.15, 0.3, 0.7)),
    Family("car", car, (0.2, 0.45, 0.85)),
    Family("earphone", earphone, (0.35, 0.35, 0.4)),
    Family("keyboard", keyboard, (0.55, 0.55, 0.6)),
    Family("knife", knife, (0.45, 0.47, 0.52)),
    Family("mug", mug, (0.9, 0.9, 0.95)),
    Family("plate", plate, (0.35, 0.55, 0.85)),
)
#: Household and food shapes the paper's categories do not cover (vbes.objects.household).
HOUSEHOLD_FAMILIES: tuple[Family, ...] = (
    Family("bun", hh.bun, (0.8, 0.58, 0.3)),
    Family("carton", hh.carton, (0.85, 0.85, 0.8)),
    Family("cup", hh.cup, (0.75, 0.2, 0.3)),
    Family("flask", hh.flask, (0.5, 0.6, 0.65)),
    Family("fruit", hh.fruit, (0.85, 0.35, 0.1)),
    Family("jar", hh.jar, (0.7, 0.45, 0.2)),
    Family("jug", hh.jug, (0.92, 0.92, 0.85)),
    Family("loaf", hh.loaf, (0.75, 0.5, 0.25)),
    Family("spray", hh.spray, (0.3, 0.3, 0.75), tilted=True),
    Family("square_bottle", hh.square_bottle, (0.35, 0.6, 0.3), tilted=True),
    Family("tub", hh.tub, (0.3, 0.65, 0.8)),
    Family("tube", hh.tube, (0.9, 0.9, 0.9)),
)
FAMILIES: dict[str, Family] = {f.name: f for f in (*PAPER_FAMILIES, *HOUSEHOLD_FAMILIES)}
