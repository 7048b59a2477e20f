"""Write the Blender fixtures of this folder with real Blender (run with the Python of a venv holding bpy 5.0.1).

    python make_blender_fixtures.py CHARACTER_WITH_ANIMATION.glb OUT_DIR [REFM_WRITTEN.bvh]
    python make_blender_fixtures.py --fbx WALK_60FPS.glb WALK_30FPS.glb OUT_DIR

Imports the glTF (made by ``refm retarget`` from the embedded CMU clip onto the embedded MPFB2 CC0
character) with Blender's glTF importer and exports it with Blender's BVH exporter (``io_anim_bvh``,
default options) as ``walk30_blender_export.bvh``. Given a BVH written by refm, it also imports that file
with Blender's BVH importer and writes the imported joint head positions per frame (metres, Y up, the
glTF axes) to ``walk30_refm_in_blender.json``, which the tests compare with refm's own reading.
"""

import json
import sys

import bpy


def _scene_from_glb(glb: str, fps: int, decimate: float):
    """A fresh scene holding the glTF at ``fps``, its meshes decimated to ``decimate`` of their faces."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = fps
    bpy.ops.import_scene.gltf(filepath=glb)
    for obj in bpy.context.scene.objects:
        if obj.type == "MESH":
            bpy.context.view_layer.objects.active = obj
            mod = obj.modifiers.new("decimate", "DECIMATE")
            mod.ratio = decimate
            bpy.ops.object.modifier_move_to_index(modifier="decimate", index=0)
            bpy.ops.object.modifier_apply(modifier="decimate")
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    start, end = (int(round(x)) for x in arm.animation_data.action.frame_range)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = start, end


# name -> FBX export options; every file is baked without key simplification.
FBX_VARIANTS = {  # Blender's FBX_SCALE_NONE declares centimetres (nodes scaled by 100), FBX_SCALE_UNITS metres
    "walk60_cm_yup.fbx": dict(apply_scale_options="FBX_SCALE_NONE", axis_up="Y", axis_forward="-Z", add_leaf_bones=False),
    "walk60_m_yup_leaf.fbx": dict(apply_scale_options="FBX_SCALE_UNITS", axis_up="Y", axis_forward="-Z", add_leaf_bones=True),
    "walk60_cm_zup.fbx": dict(apply_scale_options="FBX_SCALE_NONE", axis_up="Z", axis_forward="Y", add_leaf_bones=False),
    "walk30_m_zup_leaf.fbx": dict(apply_scale_options="FBX_SCALE_UNITS", axis_up="Z", axis_forward="Y", add_leaf_bones=True),
}

if sys.argv[1] == "--fbx":
    glb60, glb30, out_dir = sys.argv[2:5]
    for fps, glb in ((60, glb60), (30, glb30)):
        _scene_from_glb(glb, fps, 0.05)
        bpy.ops.export_scene.gltf(filepath=f"{out_dir}/walk{fps}_twin.glb", export_format="GLB", export_animations=True,
                                  export_force_sampling=True, export_optimize_animation_size=False)
        for name, options in FBX_VARIANTS.items():
            if name.startswith(f"walk{fps}_"):
                bpy.ops.export_scene.fbx(filepath=f"{out_dir}/{name}", object_types={"ARMATURE", "MESH"}, bake_anim=True,
                                         bake_anim_simplify_factor=0.0, bake_anim_use_all_actions=False,
                                         bake_anim_use_nla_strips=False, **options)
    sys.exit(0)

glb, out_dir = sys.argv[1], sys.argv[2]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.context.scene.render.fps = 60
bpy.ops.import_scene.gltf(filepath=glb)
arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
action = arm.animation_data.action
start, end = (int(round(x)) for x in action.frame_range)
bpy.context.view_layer.objects.active = arm
bpy.ops.export_anim.bvh(filepath=f"{out_dir}/walk30_blender_export.bvh", frame_start=start, frame_end=end,
                        root_transform_only=False)
if len(sys.argv) > 3:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = 60
    bpy.ops.import_anim.bvh(filepath=sys.argv[3], axis_forward="-Z", axis_up="Y", update_scene_fps=True)
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    frames = {}
    start, end = (int(round(x)) for x in arm.animation_data.action.frame_range)
    for f in range(start, end + 1):
        bpy.context.scene.frame_set(f)
        # Blender is Z up; the BVH was read with axis_up Y, so undo the importer's conversion: (x, y, z)_blender ->
        # (x, z, -y) in the file's Y-up axes.
        frames[f] = {b.name: [round(v, 6) for v in ((arm.matrix_world @ b.head)[0], (arm.matrix_world @ b.head)[2],
                                                    -(arm.matrix_world @ b.head)[1])]
                     for b in arm.pose.bones}
    with open(f"{out_dir}/walk30_refm_in_blender.json", "w") as fh:
        json.dump(frames, fh)
