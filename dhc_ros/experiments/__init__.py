"""The paper's experiments (Section IV): closed-loop simulations, tables and figures.

feature_loop.py simulates, definitions.py fixes the conditions, runner.py runs them in parallel,
report.py writes the outputs and cli.py is `dhc experiments`. No DDS, no images: the camera
model projects feature points, and the homography comes from the tracker's fitting code.
"""
