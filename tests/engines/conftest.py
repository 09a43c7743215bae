# The engine's package first: it picks MuJoCo's offscreen GL (EGL, headless) before mujoco is imported.
import shokunin.engines.mujoco  # noqa: F401
