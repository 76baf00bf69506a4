"""The learner and the model, without ROS.

Workspace, ELM, Lyapunov candidates, constraints, read-out QP, Alg. 1 (``training``),
certificate, evaluation, the one integrator, the one quaternion convention and the model file.

Imports nothing outside numpy/scipy/osqp and this sub-package; ``training`` and
``certificate`` (scipy, osqp) are imported on use, so loading a model stays cheap.
"""

from stable_vf_ros.core.model import ModelFileError, StableVectorField, load_model
from stable_vf_ros.core.workspace import Workspace

__all__ = ['ModelFileError', 'StableVectorField', 'Workspace', 'load_model']
