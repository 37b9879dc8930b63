"""The bimanual Trossen WidowX AI rig: its calibration file (config), one driver per arm (arm), the cameras
(cameras) and the simulated controllers the tests drive (simulator). The backend itself is
worker/backends/rig.py."""
