"""The vision module's model: camera, object-pose fit and matching score, in one step.

``VisionModel.observe(T_cam_obj, score)`` is what the vision source publishes: either the detected
``Cam_T_Obj`` with ``G(S) (Sigma_camera + Sigma_fit)`` (thesis eq. 2.11 applied to this project's
camera and fit models), or "not found" when the score is 0 (thesis 2.3.2), the object lies beyond
the range limit (1.51 m, thesis 2.3.3) or too few of its points face the camera.
"""

from __future__ import annotations

from dataclasses import dataclass

from numpy.typing import ArrayLike

from shared_control import checks
from shared_control.errors import InputError
from shared_control.models.base import Parameter
from shared_control.models.camera import Method
from shared_control.models.matching import MatchingModel, check_score
from shared_control.models.object_pose import ObjectPoseModel
from shared_control.uncertainty.pose import UncertainPose


@dataclass(frozen=True, eq=False)
class Detection:
    """A vision result: ``found`` with ``pose`` (``Cam_T_Obj``), or not found with the ``reason``."""

    found: bool
    pose: UncertainPose | None
    score: float
    reason: str = ""


@dataclass(frozen=True, eq=False)
class VisionModel:
    """Camera + least-squares fit + matching gain. ``include_fit=False`` gives the thesis's model
    (translation only, no rotational variance)."""

    object_pose: ObjectPoseModel
    matching: MatchingModel
    include_fit: bool = True
    name: str = "vision"
    source: str = "thesis 2.3 (camera, matching) + object_pose (rotational uncertainty)"

    @classmethod
    def default(cls, camera_method: Method = "stereo", include_fit: bool = True) -> VisionModel:
        return cls(ObjectPoseModel.default(camera_method), MatchingModel.default(), include_fit)

    def observe(self, T_cam_obj: ArrayLike, score: float, parent: str = "cam1", child: str = "knob") -> Detection:
        """The detection of an object measured at ``T_cam_obj`` with matching ``score``."""
        T = checks.as_transform("T_cam_obj", T_cam_obj)
        s = check_score(score)
        if not self.matching.found(s):
            return Detection(False, None, s, "score 0: object not found (thesis 2.3.2)")
        z = float(T[2, 3])
        cam = self.object_pose.camera
        if not cam.detectable(z):
            return Detection(False, None, s, f"distance {z:.3f} m outside (0, {cam.params.range_limit} m]")
        if self.include_fit:
            try:
                pose = self.object_pose.pose(T, parent=parent, child=child)
            except InputError as exc:
                return Detection(False, None, s, str(exc))
        else:
            pose = cam.pose(T, parent=parent, child=child)
        return Detection(True, self.matching.apply(pose, s), s)

    def pose(self, T, *, parent: str | None = "cam1", child: str | None = "knob", **context: float) -> UncertainPose:
        """The detected pose; raises :class:`InputError` when the object is not found."""
        d = self.observe(T, context.get("score", 1.0), parent or "cam1", child or "knob")
        if not d.found or d.pose is None:
            raise InputError(f"T: object not found ({d.reason})")
        return d.pose

    def parameters(self) -> tuple[Parameter, ...]:
        return (
            Parameter("include_fit", str(self.include_fit), "-", "rotational uncertainty from the fit"),
            *self.object_pose.camera.parameters(),
            *(self.object_pose.parameters() if self.include_fit else ()),
            *self.matching.parameters(),
        )


