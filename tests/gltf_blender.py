"""Imports the glTF files that `tests/fit.rs` writes (`motion.glb`, and
`walk.glb` with its contact and untangling morph targets when present, in
the directory given after `--`) into Blender, headless, and checks what
Blender made of each against its `…_expected.json`: an armature with a bone
per joint, named alike; one skinned mesh, with a shape key per morph target;
an action with a key per frame. `cargo xtask test` runs it where Blender is installed:

    blender -b --factory-startup --python tests/gltf_blender.py -- DIR
"""

import json
import os
import sys

import bpy
import numpy

# Blender 3.4's glTF importer uses `numpy.bool`, which Debian's NumPy 1.24
# no longer has (it was an alias of `bool`).
if not hasattr(numpy, "bool"):
    numpy.bool = bool


def main():
    directory = sys.argv[sys.argv.index("--") + 1]
    problems = []
    for file, expectations in [("motion.glb", "gltf_expected.json"), ("walk.glb", "walk_expected.json")]:
        if file != "motion.glb" and not os.path.exists(os.path.join(directory, file)):
            continue
        problems += [f"{file}: {p}" for p in check(directory, file, expectations)]
    if problems:
        print("Blender import problems: " + "; ".join(problems))
        sys.exit(1)


def check(directory, file, expectations):
    with open(os.path.join(directory, expectations)) as f:
        expected = json.load(f)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=os.path.join(directory, file))
    armatures = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    problems = []
    if len(armatures) != 1:
        problems.append(f"{len(armatures)} armatures")
    bones = {b.name for a in armatures for b in a.data.bones}
    missing = [name for name in expected["joints"] if name not in bones]
    if missing:
        problems.append(f"bones missing: {missing}")
    if len(meshes) != 1 or not any(m.type == "ARMATURE" for m in meshes[0].modifiers):
        problems.append("no mesh skinned to the armature")
    keys = 0
    for action in bpy.data.actions:
        for curve in action.fcurves:
            keys = max(keys, len(curve.keyframe_points))
    if keys != expected["frames"]:
        problems.append(f"{keys} keys per curve, expected {expected['frames']}")
    shape_keys = sum(
        len(m.data.shape_keys.key_blocks) - 1 for m in meshes if m.data.shape_keys is not None
    )
    if shape_keys != expected.get("targets", 0):
        problems.append(f"{shape_keys} shape keys, expected {expected.get('targets', 0)}")
    triangles = sum(len(p.vertices) - 2 for m in meshes for p in m.data.polygons)
    print(
        f"{file}: Blender {bpy.app.version_string}: {len(bones)} bones, {len(meshes)} mesh "
        f"({triangles} triangles, {shape_keys} shape keys), {len(bpy.data.actions)} action(s), "
        f"{keys} keys per curve"
    )
    return problems


main()
