"""Run by Blender's Python (bpy 5.0.1), never imported by refm: a GLB written by refm to an FBX file.

    python glb_to_fbx.py IN.glb OUT.fbx FPS

Blender's glTF importer reads the character and its animation (the scene's
frame rate set to FPS first, so keys land on frames), and its FBX exporter
writes Y up, -Z forward, centimetres with the scale applied to the data
(``FBX_SCALE_ALL``, the layout Mixamo and Unity use), no leaf bones, the
animation baked on every frame without key simplification.
"""

import sys

import bpy

source, target, fps = sys.argv[1], sys.argv[2], float(sys.argv[3])
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps = max(1, round(fps))
scene.render.fps_base = scene.render.fps / fps
bpy.ops.import_scene.gltf(filepath=source)
armature = next((o for o in scene.objects if o.type == "ARMATURE"), None)
if armature is not None and armature.animation_data is not None and armature.animation_data.action is not None:
    start, end = (int(round(x)) for x in armature.animation_data.action.frame_range)
    scene.frame_start, scene.frame_end = start, end
bpy.ops.export_scene.fbx(filepath=target, object_types={"ARMATURE", "MESH"}, apply_scale_options="FBX_SCALE_ALL",
                         axis_up="Y", axis_forward="-Z", add_leaf_bones=False, bake_anim=True, bake_anim_step=1.0,
                         bake_anim_simplify_factor=0.0, bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
                         bake_anim_force_startend_keying=True)
