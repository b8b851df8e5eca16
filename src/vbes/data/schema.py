"""The on-disk layout of an interaction-label store (schema version 2).

A store is one zarr v3 group (a folder). Images are never repeated: a *scene* (one object
configuration at its settled initial state) is rendered once from every rig camera, and the
*trials* run from it (one behavior each) only add a few numbers. ``S`` is the number of
planned scenes, ``V`` the rig's cameras, ``H x W`` their size, ``T`` the trials per scene
(behaviors per scene x trials per behavior); every array has the scene as its first axis.

::

    PATH/
      zarr.json            root group; attributes["vbes_data"] = the header (below)
      scenes/              per scene (plan arrays: one chunk; result arrays: one chunk per scene)
        committed          uint8   [S]           1 once the scene's results are all written
        split              uint8   [S]           0 train, 1 test                         (plan)
        configuration      int32   [S]           index in the catalogue split's list     (plan)
        object             int32   [S]           index into header "objects"             (plan)
        category           int32   [S]           index into header "categories"          (plan)
        pose               uint8   [S]           index into header "poses"               (plan)
        scale, yaw         float32 [S]           configuration scale, yaw (rad)          (plan)
        xy                 float32 [S, 2]        world x-y where the object was dropped  (plan)
        seed               int64   [S]           the scene's seed (reset seed of the render)
        rgb                uint8   [S, V, H, W, 3]   one shard per scene, one chunk per view
        depth              float32 [S, V, H, W]      z-depth in metres, same chunking
        intrinsics         float32 [S, V, 3, 3]
        world_T_cam        float32 [S, V, 4, 4]      OpenCV camera frame (x right, y down)
        box_center         float32 [S, 3]            world axis-aligned GT box of the object
        box_half_extents   float32 [S, 3]
        object_pose        float32 [S, 7]            settled centroid xyz + quaternion wxyz
      trials/              per scene and trial (chunk: one scene)
        behavior           int16   [S, T]        index into header "behaviors"           (plan)
        seed               int64   [S, T]        episode reset seed (sets the goal)      (plan)
        success            uint8   [S, T]        1 success, 0 failure
        final_distance     float32 [S, T]        object centroid to goal at the end (m)
        steps              int32   [S, T]
        blowup             uint8   [S, T]        1 if physics blew up (never a success)
        goal               float32 [S, T, 3]
        final_pose         float32 [S, T, 7]     centroid xyz + quaternion wxyz at the end
      scenes/digest        uint64  [S, 13, 2]    per result chunk of the scene (layout order):
                                                 byte size and 64-bit BLAKE2b of the chunk file

The header (root attributes ``vbes_data``) holds ``schema_version``, ``vbes_version``,
``git_commit``, ``created``, the collection config (``collect``), the resolved catalogue
config (``catalogue``), library spec (``library``) and env config (``env``), the
``plan_digest`` (sha256 of the work plan), the vocabularies ``behaviors`` (library order),
``objects``, ``categories``, ``poses``, ``splits``, the camera ``cameras`` names and the
sizes ``scenes``, ``trials_per_scene``, ``views``, ``height``, ``width``; the library's
content digest ``library_digest`` (:func:`vbes.behaviors.base.library_digest`) and
``plan_chunks``, the byte size and BLAKE2b of every chunk file of the plan arrays.

Commit protocol: plan arrays are written when the store is created (in a temporary folder
renamed into place). A scene's result chunks are encoded by the worker that ran it (the
bytes zarr would write, ``vbes.data.store.SceneEncoder``), then written by the one writer,
each to a temporary file that is fsynced and renamed over the chunk; then the scene's
``digest`` chunk (size and hash of each of those files, with a CRC32C of its own), and only
then is its ``committed`` entry set (the mask's single chunk is replaced the same way, also
CRC32C-checked). Readers use
only committed scenes, so a scene that was being written when the collector died is
invisible and is redone on resume; a committed scene's chunks are never rewritten.

Integrity: readers (:meth:`vbes.data.store.SceneStore.read`) check every chunk they read
against its digest and refuse a missing or damaged one (zarr itself would read a missing
chunk as zeros). ``vbes data verify`` checks all of them; a resumed collection checks them
too and collects a damaged scene again (and rebuilds damaged plan arrays, array metadata or
commit mask), ending byte-identical to an undamaged store. The one writer holds an flock on
the store folder, which the kernel releases if it dies.
"""

from __future__ import annotations

from dataclasses import dataclass

SCHEMA_VERSION = 2
HEADER_KEY = "vbes_data"
COMMITTED = "scenes/committed"
DIGEST = "scenes/digest"
#: Result arrays per scene (non-plan, non-index entries of :func:`layout`): the rows of a digest.
RESULT_ARRAYS = 13
SPLITS = ("train", "test")
POSES = ("upright", "side")


@dataclass(frozen=True)
class ArraySpec:
    """One array of the layout: its name, dtype and the shape after the scene axis."""

    name: str
    dtype: str
    shape: tuple[int, ...]
    plan: bool = False
    """Written in full at creation (one chunk) rather than one chunk per committed scene."""
    per_view: bool = False
    """Sharded: one shard per scene, one inner chunk per view (views are read separately)."""
    index: bool = False
    """The per-scene digest of the other result chunks (written by the writer, not a worker)."""


def layout(views: int, height: int, width: int, trials: int) -> list[ArraySpec]:
    """Every array of a store with this rig and number of trials per scene."""
    v, h, w, t = views, height, width, trials
    return [
        ArraySpec(COMMITTED, "uint8", (), plan=True),
        ArraySpec("scenes/split", "uint8", (), plan=True),
        ArraySpec("scenes/configuration", "int32", (), plan=True),
        ArraySpec("scenes/object", "int32", (), plan=True),
        ArraySpec("scenes/category", "int32", (), plan=True),
        ArraySpec("scenes/pose", "uint8", (), plan=True),
        ArraySpec("scenes/scale", "float32", (), plan=True),
        ArraySpec("scenes/yaw", "float32", (), plan=True),
        ArraySpec("scenes/xy", "float32", (2,), plan=True),
        ArraySpec("scenes/seed", "int64", (), plan=True),
        ArraySpec("scenes/rgb", "uint8", (v, h, w, 3), per_view=True),
        ArraySpec("scenes/depth", "float32", (v, h, w), per_view=True),
        ArraySpec("scenes/intrinsics", "float32", (v, 3, 3)),
        ArraySpec("scenes/world_T_cam", "float32", (v, 4, 4)),
        ArraySpec("scenes/box_center", "float32", (3,)),
        ArraySpec("scenes/box_half_extents", "float32", (3,)),
        ArraySpec("scenes/object_pose", "float32", (7,)),
        ArraySpec("trials/behavior", "int16", (t,), plan=True),
        ArraySpec("trials/seed", "int64", (t,), plan=True),
        ArraySpec("trials/success", "uint8", (t,)),
        ArraySpec("trials/final_distance", "float32", (t,)),
        ArraySpec("trials/steps", "int32", (t,)),
        ArraySpec("trials/blowup", "uint8", (t,)),
        ArraySpec("trials/goal", "float32", (t, 3)),
        ArraySpec("trials/final_pose", "float32", (t, 7)),
        ArraySpec(DIGEST, "uint64", (RESULT_ARRAYS, 2), index=True),
    ]
