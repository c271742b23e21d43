"""Topic names, schema names, stream roles and label keys: the one place they are spelled."""

from __future__ import annotations

# --- stream roles -------------------------------------------------------------------------------
ROLE_COLOR = "color"
ROLE_DEPTH = "depth"
ROLE_CAMERA_INFO = "camera_info"
ROLE_DEPTH_CAMERA_INFO = "depth_camera_info"
ROLE_JOINTS = "joints"
ROLE_KEYPOINTS = "keypoints"
ROLE_TF = "tf"
ROLE_GT_BOX = "gt_box"
ROLE_GT_OBJECT = "gt_object"
ROLE_GT_JOINTS = "gt_joints"
ROLES: tuple[str, ...] = (
    ROLE_COLOR,
    ROLE_DEPTH,
    ROLE_CAMERA_INFO,
    ROLE_DEPTH_CAMERA_INFO,
    ROLE_JOINTS,
    ROLE_KEYPOINTS,
    ROLE_TF,
    ROLE_GT_BOX,
    ROLE_GT_OBJECT,
    ROLE_GT_JOINTS,
)

# --- topics the project writes (generator, import-video, exports) ---------------------------------
TOPIC_COLOR = "/camera/color/image_raw/compressed"
TOPIC_COLOR_INFO = "/camera/color/camera_info"
TOPIC_DEPTH = "/camera/depth/image_raw"
TOPIC_DEPTH_INFO = "/camera/depth/camera_info"
TOPIC_JOINTS = "/joint_states"
TOPIC_TF = "/tf"
TOPIC_KEYPOINTS = "/handover/keypoints"
TOPIC_GT_BOX = "/handover/gt/object_box"
TOPIC_GT_OBJECT = "/handover/gt/object_pose"
TOPIC_GT_JOINTS = "/handover/gt/robot_joints"
TOPIC_ANNOTATIONS = "/handover/labels/annotations"

# --- JSON schemas of the project's own topics (message encoding "json") ---------------------------
# Keypoints2D: {"names": [str], "x": [px], "y": [px], "confidence": [0..1]}  (BlazePose-33 names)
SCHEMA_KEYPOINTS = "handover_studio.Keypoints2D"
# ObjectBox: {"box_xywh": [x, y, w, h] px, "absent": bool, "cover": 0..8, "visible_fraction": 0..1}
SCHEMA_GT_BOX = "handover_studio.ObjectBox"
# ObjectPose: {"frame_id": str, "position_m": [x,y,z], "rotation_xyzw": [x,y,z,w], "size_m": [sx,sy,sz], "name": str}
SCHEMA_GT_OBJECT = "handover_studio.ObjectPose"

# --- recording metadata (MCAP metadata record names) ----------------------------------------------
META_SCENARIO = "handover_studio.scenario"  # attributes: participant, pose, object, height, depth, ...

# --- environment ----------------------------------------------------------------------------------
ENV_MODELS_DIR = "HANDOVER_STUDIO_MODELS"
ENV_STRICT = "HANDOVER_STUDIO_STRICT"

# --- labels (app/labels) ---------------------------------------------------------------------------
LABELS_DB_NAME = "handover_labels.sqlite"  # one per recordings folder, beside the recordings
SCHEMA_IMAGE_ANNOTATIONS = "foxglove.ImageAnnotations"  # the MCAP label sidecar's schema (JSON)
META_LABELS = "handover_studio.labels"  # sidecar metadata record: the keys of every track, as JSON
