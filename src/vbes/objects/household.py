"""Household and food families beyond the paper's categories: the shapes people put in
front of a robot (cartons, fruit, bread, jars, tubs, cups, tubes, sprays, bottles of other
profiles).

Same conventions as :mod:`vbes.objects.families`: a seeded generator per family returning a
watertight mesh in metres (resting on z = 0 after :func:`vbes.objects.meshes.to_object`) and
the parameters it drew. Base sizes are ~5-25 cm before a configuration's U(0.8, 1.5) scale.
These families widen what a selector trains on (the paper's ShapeNet categories alone leave
it keyed to their shapes) and are the transport task's rigid items.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from vbes.objects import shapes as sh
from vbes.objects.shapes import Params, u


def carton(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Boxes and cartons of many proportions (cereal box, shoe box, juice carton), bevelled;
    some with a gable top and its sealed fin (milk cartons)."""
    p = {
        "width": math.exp(u(rng, math.log(0.04), math.log(0.16))),
        "depth": math.exp(u(rng, math.log(0.03), math.log(0.10))),
        "height": math.exp(u(rng, math.log(0.04), math.log(0.24))),
        "bevel": u(rng, 0.001, 0.006),
        "gable": float(rng.random() < 0.35),
        "gable_height": u(rng, 0.25, 0.45),
    }
    w, d, h, b = p["width"], min(p["depth"], p["width"]), p["height"], p["bevel"]
    body = sh.rounded_box((w, d, h), b, (0, 0, h / 2))
    if not p["gable"]:
        return body, p
    g = d * p["gable_height"]
    # roof: a prism from the top rectangle to a ridge along x, then a thin fin on the ridge
    roof = sh.hull(
        [[sx * w / 2, sy * d / 2, h - 0.002] for sx in (-1, 1) for sy in (-1, 1)]
        + [[sx * w / 2, 0, h + g] for sx in (-1, 1)]
    )
    fin = sh.box((w, 0.004, 0.012), (0, 0, h + g + 0.004))
    return sh.union([body, roof, fin]), p


def fruit(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Apples, oranges, lemons and pears: a revolved spheroid (or a pear's two lobes) with
    dimples at the poles and, on most, a stem; lemons lie on their side."""
    kind = int(rng.integers(4))  # 0 round, 1 flattened (orange/tomato), 2 oblong (lemon), 3 pear
    p = {
        "kind": float(kind),
        "radius": u(rng, 0.025, 0.045) if kind < 2 else u(rng, 0.025, 0.038),
        "height_ratio": (u(rng, 0.85, 1.05), u(rng, 0.7, 0.9), u(rng, 1.2, 1.5), u(rng, 1.2, 1.5))[kind],
        "dent_top": u(rng, 0.0, 0.25),
        "dent_bottom": u(rng, 0.0, 0.15),
        "stem": float(rng.random() < 0.7 and kind != 1),
        "stem_length": u(rng, 0.006, 0.02),
        "squash": u(rng, 0.88, 1.0),
    }
    R, hr = p["radius"], p["height_ratio"]
    h = 2 * R * hr
    t = np.linspace(0.0, 1.0, 24)
    r = R * np.sin(math.pi * t)
    if kind == 3:  # pear: a narrower upper lobe
        r = r * (1.0 - 0.45 * np.clip((t - 0.35) / 0.65, 0, 1) ** 1.2)
    z = h * (1 - np.cos(math.pi * t)) / 2
    # dimples: the poles sink into the body near the axis
    near = np.clip(1 - r / (0.5 * R), 0, 1) ** 2
    z = np.where(t > 0.5, z - p["dent_top"] * R * near, z + p["dent_bottom"] * R * near)
    profile = [(0.0, float(z[0]))] + [(float(a), float(b)) for a, b in zip(r[1:-1], z[1:-1], strict=True)]
    profile.append((0.0, float(z[-1])))
    body = sh.revolve(profile, sections=32)
    parts = [body]
    if p["stem"]:
        top = float(z[-1])
        parts.append(sh.cylinder(R * 0.06 + 0.0015, p["stem_length"] + 0.004, (0, 0, top + p["stem_length"] / 2)))
    mesh = sh.union(parts)
    mesh.apply_scale([1.0, p["squash"], 1.0])
    if kind == 2:  # lemons rest lying down
        mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
    return mesh, p


def loaf(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Bread loaves and baguettes: a superellipsoid, squarer at the sides, flat at the bottom."""
    baguette = rng.random() < 0.3
    p = {
        "baguette": float(baguette),
        "length": u(rng, 0.2, 0.26) if baguette else u(rng, 0.14, 0.24),
        "width": u(rng, 0.045, 0.07) if baguette else u(rng, 0.08, 0.13),
        "height": u(rng, 0.035, 0.06) if baguette else u(rng, 0.06, 0.11),
        "vertical": u(rng, 0.4, 0.8),
        "horizontal": u(rng, 0.2, 0.6) if not baguette else u(rng, 0.8, 1.0),
        "cut": u(rng, 0.15, 0.35),
    }
    L, W, H = p["length"], p["width"], p["height"]
    # the bottom `cut` of a taller superellipsoid is removed: a flat base, a domed crust
    c = H / (2 - p["cut"])
    solid = sh.superellipsoid((L / 2, W / 2, c), p["vertical"], p["horizontal"])
    floor = sh.box((L * 2, W * 2, c * 2), (0, 0, -c * (1 - p["cut"]) - c))
    return sh.difference([solid, floor]), p


def bun(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Buns, rolls and muffins: a flattened dome on a flat base (a muffin has a cup below)."""
    muffin = rng.random() < 0.3
    p = {
        "muffin": float(muffin),
        "radius": u(rng, 0.03, 0.06),
        "dome": u(rng, 0.45, 0.75),
        "elongation": u(rng, 1.0, 1.4),
        "cup_height": u(rng, 0.02, 0.035),
        "cup_taper": u(rng, 0.75, 0.9),
    }
    R, k = p["radius"], p["dome"]
    a = np.linspace(0, math.pi / 2, 12)
    if muffin:
        hc, rb = p["cup_height"], R * p["cup_taper"]
        prof = [(0.0, 0.0), (rb, 0.0), (R * 0.96, hc)] + [(R * math.cos(x), hc + R * k * math.sin(x)) for x in a[:-1]]
        prof.append((0.0, hc + R * k))
    else:
        prof = [(0.0, 0.0)] + [(R * math.cos(x) ** 0.8, R * k * math.sin(x)) for x in a[:-1]] + [(0.0, R * k)]
    mesh = sh.revolve(prof, sections=32)
    mesh.apply_scale([p["elongation"], 1.0, 1.0])
    return mesh, p


def jar(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Closed jars: a body with a rounded shoulder, a short neck and a wider screw lid."""
    p = {
        "radius": u(rng, 0.028, 0.05),
        "height": u(rng, 0.06, 0.14),
        "shoulder": u(rng, 0.005, 0.02),
        "neck": u(rng, 0.8, 0.95),
        "lid_height": u(rng, 0.01, 0.025),
        "lid_overhang": u(rng, 0.0, 0.004),
    }
    R, H, s = p["radius"], p["height"], p["shoulder"]
    rn, lh = R * p["neck"], p["lid_height"]
    body = sh.smooth_profile([(R - 0.003, 0.0), (R, 0.003), (R, H - s), (rn, H), (rn, H + 0.006)])
    rl = rn + p["lid_overhang"] + 0.001
    prof = [(0.0, 0.0), *body, (rl, H + 0.004), (rl, H + 0.004 + lh), (0.0, H + 0.004 + lh)]
    return sh.revolve(prof), p


def tub(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Food tubs (yoghurt, margarine, take-away): tapered, round or square; open with a rim,
    or closed with a lid."""
    p = {
        "radius": u(rng, 0.035, 0.07),
        "height": u(rng, 0.035, 0.10),
        "taper": u(rng, 0.72, 0.92),
        "wall": u(rng, 0.003, 0.005),
        "square": float(rng.random() < 0.4),
        "lid": float(rng.random() < 0.45),
    }
    R, H, k, t = p["radius"], p["height"], p["taper"], p["wall"]
    if p["square"]:
        outer = sh.hull(
            [[sx * R * k, sy * R * k, 0.0] for sx in (-1, 1) for sy in (-1, 1)]
            + [[sx * R, sy * R, H] for sx in (-1, 1) for sy in (-1, 1)]
        )
        lip = sh.rounded_box((2 * R + 0.006, 2 * R + 0.006, 0.005), 0.002, (0, 0, H - 0.0025))
        if p["lid"]:
            return sh.union([outer, lip]), p
        inner = sh.hull(
            [[sx * (R * k - t), sy * (R * k - t), t] for sx in (-1, 1) for sy in (-1, 1)]
            + [[sx * (R - t), sy * (R - t), H + 0.01] for sx in (-1, 1) for sy in (-1, 1)]
        )
        return sh.difference([sh.union([outer, lip]), inner]), p
    rb = R * k
    if p["lid"]:
        prof = [(0.0, 0.0), (rb, 0.0), (R, H - 0.005), (R + 0.003, H - 0.005), (R + 0.003, H), (0.0, H)]
    else:
        prof = [
            (0.0, 0.0),
            (rb, 0.0),
            (R, H - 0.004),
            (R + 0.003, H - 0.004),
            (R + 0.003, H),
            (R - t, H),
            (rb - t, t),
            (0.0, t),
        ]
    return sh.revolve(prof), p


def cup(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Handle-less cups and tumblers (paper cups, glasses): hollow, widening upwards, a rim bead."""
    p = {
        "bottom_radius": u(rng, 0.02, 0.035),
        "flare": u(rng, 1.05, 1.45),
        "height": u(rng, 0.06, 0.14),
        "wall": u(rng, 0.003, 0.005),
        "base": u(rng, 0.003, 0.012),
    }
    rb, H, t = p["bottom_radius"], p["height"], p["wall"]
    rt = rb * p["flare"]
    prof = [
        (0.0, 0.0),
        (rb, 0.0),
        (rt, H - 0.003),
        (rt + 0.0015, H),
        (rt - t, H),
        (rb - t, p["base"] + t),
        (0.0, p["base"] + t),
    ]
    return sh.revolve(prof), p


def tube(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Squeeze tubes lying flat (toothpaste, cream): round at the cap, flattening to a crimped
    seal at the far end."""
    p = {
        "length": u(rng, 0.10, 0.20),
        "radius": u(rng, 0.012, 0.022),
        "seal_width": u(rng, 1.3, 1.7),
        "cap_radius": u(rng, 0.55, 0.9),
        "cap_length": u(rng, 0.01, 0.022),
    }
    L, r = p["length"], p["radius"]
    half_seal = r * p["seal_width"]

    def s(x: float) -> float:
        return (x / L) ** 1.5

    body = sh.loft_x(L, lambda x: r + (half_seal - r) * s(x), lambda x: r * (1 - s(x)) + 0.0015 * s(x))
    seal = sh.box((0.008, 2 * half_seal, 0.003), (L, 0, 0))
    cap = sh.cylinder(r * p["cap_radius"], p["cap_length"] + 0.002, (-p["cap_length"] / 2 + 0.001, 0, 0), axis="x")
    return sh.union([body, seal, cap]), p


def spray(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Aerosol cans and pump bottles: a cylinder, a domed shoulder, a cap or a pump head with
    a sideways nozzle."""
    pump = rng.random() < 0.4
    p = {
        "pump": float(pump),
        "radius": u(rng, 0.02, 0.035),
        "height": u(rng, 0.09, 0.19),
        "dome": u(rng, 0.2, 0.5),
        "cap_height": u(rng, 0.02, 0.045),
        "nozzle": u(rng, 0.012, 0.03),
    }
    R, H, hd, hc = p["radius"], p["height"], p["dome"] * p["radius"], p["cap_height"]
    a = np.linspace(0, math.pi / 2, 8)
    dome = [(R * math.cos(x), H + hd * math.sin(x)) for x in a]
    if pump:
        rn = R * 0.3
        prof = [
            (0.0, 0.0),
            (R - 0.002, 0.0),
            (R, 0.002),
            *dome[:-1],
            (rn, H + hd),
            (rn, H + hd + hc),
            (0.0, H + hd + hc),
        ]
        head = sh.rounded_box((p["nozzle"] + rn * 2, rn * 1.6, 0.012), 0.002, (p["nozzle"] / 2, 0, H + hd + hc))
        return sh.union([sh.revolve(prof), head]), p
    rc = R * 0.92
    prof = [
        (0.0, 0.0),
        (R - 0.002, 0.0),
        (R, 0.002),
        *dome[:-1],
        (rc, H + hd * 0.9),
        (rc, H + hd + hc),
        (0.0, H + hd + hc),
    ]
    return sh.revolve(prof), p


def _neck_and_cap(z0: float, rn: float, length: float, cap: float) -> trimesh.Trimesh:
    return sh.revolve(
        [
            (0.0, z0 - 0.004),
            (rn, z0 - 0.004),
            (rn, z0 + length),
            (rn + 0.002, z0 + length),
            (rn + 0.002, z0 + length + cap),
            (0.0, z0 + length + cap),
        ]
    )


def square_bottle(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Square and rectangular bottles (spirits, sauces, shampoo): a rounded-box body, a
    sloped shoulder up to a round neck and cap."""
    p = {
        "width": u(rng, 0.04, 0.085),
        "depth": u(rng, 0.5, 1.0),
        "height": u(rng, 0.08, 0.18),
        "corner": u(rng, 0.003, 0.015),
        "shoulder": u(rng, 0.01, 0.04),
        "neck_radius": u(rng, 0.008, 0.016),
        "neck_length": u(rng, 0.01, 0.04),
        "cap": u(rng, 0.008, 0.02),
    }
    w, h = p["width"], p["height"]
    d = w * p["depth"]
    body = sh.rounded_box((w, d, h), p["corner"], (0, 0, h / 2))
    rn, hs = p["neck_radius"], p["shoulder"]
    ring = [[rn * math.cos(a), rn * math.sin(a), h + hs] for a in np.linspace(0, 2 * math.pi, 16, endpoint=False)]
    c = min(p["corner"], w / 4)
    shoulder = sh.hull([[sx * (w / 2 - c), sy * (d / 2 - c), h - 0.002] for sx in (-1, 1) for sy in (-1, 1)] + ring)
    return sh.union([body, shoulder, _neck_and_cap(h + hs, rn, p["neck_length"], p["cap"])]), p


def flask(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Flasks and flat bottles (hip flask, canteen, dish soap): a flattened round body with
    a shoulder, a round neck and cap."""
    p = {
        "radius": u(rng, 0.03, 0.06),
        "flatness": u(rng, 0.35, 0.65),
        "height": u(rng, 0.08, 0.17),
        "shoulder": u(rng, 0.01, 0.035),
        "neck_radius": u(rng, 0.007, 0.013),
        "neck_length": u(rng, 0.008, 0.03),
        "cap": u(rng, 0.008, 0.02),
    }
    R, H, hs, rn = p["radius"], p["height"], p["shoulder"], p["neck_radius"]
    outline = sh.smooth_profile([(R - 0.006, 0.0), (R, 0.008), (R, H), (rn * 1.5 / p["flatness"], H + hs)])
    body = sh.revolve([(0.0, 0.0), *outline, (0.0, H + hs)])
    body.apply_scale([1.0, p["flatness"], 1.0])
    return sh.union([body, _neck_and_cap(H + hs, rn, p["neck_length"], p["cap"])]), p


def jug(rng: np.random.Generator) -> tuple[trimesh.Trimesh, Params]:
    """Bottles with a handle (milk and detergent jugs): a rounded-box body, a neck off to
    one side and a loop handle on the other."""
    p = {
        "width": u(rng, 0.07, 0.12),
        "depth": u(rng, 0.6, 0.95),
        "height": u(rng, 0.10, 0.20),
        "corner": u(rng, 0.008, 0.02),
        "neck_radius": u(rng, 0.01, 0.018),
        "handle_span": u(rng, 0.3, 0.45),
        "handle_reach": u(rng, 0.018, 0.03),
        "handle_thickness": u(rng, 0.006, 0.01),
    }
    w, h = p["width"], p["height"]
    d = w * p["depth"]
    body = sh.rounded_box((w, d, h), p["corner"], (0, 0, h / 2))
    rn = p["neck_radius"]
    xn = -w / 2 + rn + p["corner"] + 0.004
    neck = _neck_and_cap(h, rn, 0.015, 0.012)
    neck.apply_translation([xn, 0, 0])
    span = p["handle_span"] * h / 2
    handle = sh.side_handle(span, p["handle_reach"], p["handle_thickness"], w / 2 - 0.006, h - span - 0.01, inset=0.006)
    return sh.union([body, neck, handle]), p
