"""animation.bvh of the human model read by Blender's own BVH importer (pip bpy)."""
import numpy as np

from depth_mocap.core.frames import T_BCAM_CAM
from depth_mocap.core.human import BodyDimensions, HumanModel, forward_keypoints
from depth_mocap.core.keypoints import KEYPOINT_INDEX as K
from depth_mocap.core.motion.bvh_write import HUMAN_BVH_JOINTS, write_human_bvh
from depth_mocap.core.motion.mocap import R_WORLD_MOCAP

#: Blender bone whose head is the key-point
HEADS = {"Hips": "waist", "LeftArm": "left_shoulder", "RightArm": "right_shoulder", "LeftForeArm": "left_elbow",
         "RightForeArm": "right_elbow", "LeftHand": "left_wrist", "RightHand": "right_wrist",
         "LeftUpLeg": "left_hip", "RightUpLeg": "right_hip", "LeftLeg": "left_knee", "RightLeg": "right_knee",
         "LeftFoot": "left_ankle", "RightFoot": "right_ankle"}


def test_blender_imports_the_human_bvh(blender, tmp_path):
    bpy = blender
    m = HumanModel.build(BodyDimensions.from_height(1.68))
    rng = np.random.default_rng(4)
    poses = [m.random_pose(rng, margin=0.05) for _ in range(6)]
    path = write_human_bvh(tmp_path / "animation.bvh", m, np.stack([p.root_pos_m for p in poses]),
                           np.stack([p.root_quat_wxyz for p in poses]), np.stack([p.joint_angles_rad for p in poses]),
                           30.0)
    assert not (tmp_path / "animation.bvh.part").exists()
    bpy.ops.import_anim.bvh(filepath=str(path), global_scale=1.0, frame_start=1, use_fps_scale=False,
                            update_scene_fps=True, update_scene_duration=True, axis_forward="-Z", axis_up="Y")
    arm = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(arm) == 1
    arm = arm[0]
    assert len(arm.data.bones) == len(HUMAN_BVH_JOINTS) == 19
    assert set(arm.data.bones.keys()) == {j[0] for j in HUMAN_BVH_JOINTS}
    scene = bpy.context.scene
    assert scene.render.fps == 30
    assert tuple(arm.animation_data.action.frame_range) == (1.0, float(len(poses)))  # the importer never shortens the scene
    # Blender's importer maps the file's y-up frame to z-up exactly like the repo's reader
    R = R_WORLD_MOCAP @ T_BCAM_CAM[:3, :3]
    worst = 0.0
    for f, pose in enumerate(poses, start=1):
        scene.frame_set(f)
        want = forward_keypoints(m, pose) @ R.T
        mw = np.array(arm.matrix_world)
        for bone, kp in HEADS.items():
            head = np.array(arm.pose.bones[bone].head)
            got = mw[:3, :3] @ head + mw[:3, 3]
            worst = max(worst, float(np.abs(got - want[K[kp]]).max()))
    print(f"Blender BVH import: {len(arm.data.bones)} bones, largest key-point deviation {worst * 1000:.3f} mm "
          f"over {len(poses)} frames")
    assert worst < 1e-4   # 6-decimal file precision (about 1e-6 m and 1e-6 deg)
