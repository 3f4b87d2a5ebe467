"""The deployable actor: :class:`Policy` (torch, numpy and OpenCV only; never MuJoCo)."""

from robo_asym.deploy.policy import Policy, PolicyMetadata

__all__ = ["Policy", "PolicyMetadata"]
