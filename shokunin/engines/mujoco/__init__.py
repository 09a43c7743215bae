"""MuJoCo as the simulated cell's physics: the model from a scene (mjcf), stepping and rendering it (physics)."""
