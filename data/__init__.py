"""vlink.data: Kinect v2-style RGB-D synthesis of ball scenes in pybullet."""
