"""Analyses of trained policies.

* :mod:`mv_bench.analysis.features` (recordings in :mod:`~mv_bench.analysis.feature_recording`):
  ``mv-bench analyze-features``, where the spatial
  soft-argmax keypoints of a multiview and a fixed-view policy land in 3D (the paper's
  "Learned Feature Analysis", Fig. 8).
* :mod:`mv_bench.analysis.geometry`: its pure geometry (keypoints to pixels, reprojection
  with the observation's depth image, spreads), usable offline on a dataset's records.

Importing this package imports neither torch nor robosuite.
"""
