"""workcell.learning: learning from demonstration by remote lead-through teaching (thesis chapter 5).

Transport-free and testable on arrays; the learner process, `tools/workcell learn` and the
reproduction trials wire it to demonstrations logged over LCM and to rt_controller.

    dtw            synchronisation of demonstrations onto a reference by DTW (5.1)-(5.6), through
                   the C++ kernel workcell._kernels
    decomposition  the SVM action classifier (5.7)-(5.13) and the split search of Algorithm 1
    gmr            GMM by EM with k-means initialisation, Gaussian mixture regression (5.14)-(5.17),
                   the number of components by BIC: GmrSkill
    skill_model    the learned model as a YAML file and as the SKILL_MODEL message (skill_model_t)

docs/learning.md describes the method and the figures.
"""
from .decomposition import ActionDecomposer, labels_from_splits, split_points, splits_from_labels
from .dtw import Synchronisation, Warp, synchronise, warp
from .gmr import GmrSkill, validate_mixture
from .skill_model import SkillModel, SkillModelError

__all__ = [
    "ActionDecomposer", "labels_from_splits", "split_points", "splits_from_labels",
    "Synchronisation", "Warp", "synchronise", "warp",
    "GmrSkill", "validate_mixture",
    "SkillModel", "SkillModelError",
]
