"""The project's own files (2D tracks, first-frame markers, JSON helpers) and other detectors'
keypoints: OpenPose, COCO keypoint JSON, BlazePose landmarks (``keypoint_files`` tells them
apart).

May import: core.body (and core.errors, core.parallel, core.presets).
"""
