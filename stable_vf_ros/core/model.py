"""The learned model: a stable vector field with its metadata, and its JSON model file.

File format (``"format": "stable_vf_ros/model"``, ``"version": 3``): one JSON object
``{"format", "version", "sha256", "content"}``. ``content`` holds every array as nested lists
of Python floats (``repr`` round-trips bit-exactly), the metadata (frame id, units, axes, goal,
goal orientation, workspace), the normalisation, the ELM weights, the Lyapunov candidate
(``{"type": "quadratic", "P"}``, ``{"type": "neural", "eps", "input_weights", "biases",
"output_weights"}`` or ``{"type": "wsaqf", "scale", "P0", "P", "mu", "offset"}``), the
optional run-time safety filter (``{"decay_rate", "barrier_rate", "goal_velocity"}``,
version 3; :mod:`~stable_vf_ros.core.safety`), the training report and the
certificate. Version 2 files have no filter and read as such. Version 1 (before candidates
had types other than quadratic) has the same layout with a quadratic candidate and is read as
such. ``content.space`` is ``"task"`` (positions, the default when absent: files written
before it existed), ``"joint"`` (the axes are joint names, positions joint angles) or
``"pose"`` (position axes then ``rx, ry, rz``: the rotation vector ``log(q_goal^-1 q)`` of the
orientation relative to ``goal_orientation``, radians). ``content.demonstrated_speed`` is the
fastest demonstrated speed (units/s), the base of the generator's hard speed cap; files
written before it existed read the RMS speed (``normalisation.output_scale``) instead.
``sha256`` is the hex digest of the canonical JSON
(sorted keys, no whitespace) of ``{"format", "version", "content"}``, so any corruption or
truncation is detected on load. No pickle anywhere.

Loading refuses, with :class:`ModelFileError` only, anything that is not such a file: files
over :data:`MAX_FILE_BYTES` (unread), JSON with more than :data:`MAX_JSON_ITEMS` items or nested
deeper than :data:`MAX_JSON_DEPTH` or with integers or floats longer than
:data:`MAX_NUMBER_CHARS` characters (checked in chunks before parsing:
:mod:`~stable_vf_ros.core.json_bounds`), the non-standard constants ``NaN`` /
``Infinity``, arrays with non-finite, subnormal or too large entries and scales out of range
(:mod:`~stable_vf_ros.core.content`, also for the Lyapunov candidate), and a field that is not
finite at the goal, the workspace centre and the workspace corners, or whose Jacobian bound is
not finite. A ``MemoryError`` while loading becomes a :class:`ModelFileError` too.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stable_vf_ros.core import signing
from stable_vf_ros.core.certificate.result import Certificate
from stable_vf_ros.core.content import (
    checked_array,
    checked_scale,
)
from stable_vf_ros.core.elm import ExtremeLearningMachine
from stable_vf_ros.core.files import to_plain, write_text_atomically
from stable_vf_ros.core.json_bounds import JsonBoundsError, check_json_bounds
from stable_vf_ros.core.lyapunov.candidates import (
    CertifiableCandidate,
    QuadraticLyapunov,
    candidate_from_content,
)
from stable_vf_ros.core.quaternion import normalized
from stable_vf_ros.core.safety import RADIAL_KINDS, SafetyFilter, fused_filter
from stable_vf_ros.core.workspace import Workspace

FORMAT_TAG = 'stable_vf_ros/model'
FORMAT_VERSION = 3
#: What a model's axes can be (``content.space``).
SPACES = ('task', 'joint', 'pose')
READABLE_VERSIONS = (1, 2, 3)
"""Versions :func:`load_model` reads (1: quadratic candidate only; 2: no safety filter)."""
DEFAULT_AXES = ('x', 'y', 'z')
# Limits applied when loading. A trained model file is tens of kB to a few MB; the largest
# the trainer can write today (test/model_memory.py: R = 100 000 hidden neurons, the cap of
# hidden_neurons, d = 10 = MAX_CORNER_DIMS, and the report's constraint points of 6 rounds x
# 100 iterations of Alg. 1) is 47.9 MB with 2.33 million JSON items, 2.2 million of them the
# network's R (2d + 1) weights, ~21 bytes each. The limits are that times a margin of 2,
# rounded up (a d = 20 network at the R cap still fits); loading one at the limits takes at
# most 10x its size + 200 MB of memory (test/core/test_model_memory.py).
MAX_FILE_BYTES = 96 * 2**20
"""Largest model file, bytes (2 x 47.9 MB, rounded up to 96 MiB); refused by its size."""
MAX_JSON_ITEMS = 5_000_000
"""Most JSON items (values and keys, counted by separators; 2 x 2.33 million, rounded up)."""
MAX_JSON_DEPTH = 64
MAX_NUMBER_CHARS = 40
#: Corners are evaluated at load up to this dimension (2**d points).
MAX_CORNER_DIMS = 10
#: Hidden activations (points x neurons) evaluated at once by the load-time field check.
EVALUATION_BATCH_VALUES = 2**22


class ModelFileError(ValueError):
    """A model file is missing, corrupt, truncated, foreign, of another version or inconsistent."""


def default_axes(n_dims: int) -> tuple[str, ...]:
    """``('x', 'y', 'z')[:d]`` for d <= 3, else ``('q0', ..., 'q{d-1}')`` (joint space)."""
    return DEFAULT_AXES[:n_dims] if n_dims <= 3 else tuple(f'q{i}' for i in range(n_dims))


class StableVectorField:
    """A vector field v(x) learned with stability constraints, plus what a user needs to run it.

    Parameters
    ----------
    elm : ExtremeLearningMachine
        Trained network.
    lyapunov_matrix : array_like, shape (n_dims, n_dims), or CertifiableCandidate
        The Lyapunov candidate used in training: its matrix P (the quadratic candidate
        ``1/2 (x - x*)^T P (x - x*)``) or the candidate object itself
        (:class:`~stable_vf_ros.core.lyapunov.QuadraticLyapunov`,
        :class:`~stable_vf_ros.core.lyapunov.NeuralLyapunov` or
        :class:`~stable_vf_ros.core.lyapunov.WsaqfLyapunov`, with the same goal).
    goal : array_like, shape (n_dims,)
        Attractor x*.
    workspace : Workspace
        Omega.
    frame_id, units : str
        Frame and length unit of positions (velocities are ``units`` per second).
    axes : sequence of str, optional
        Name of each dimension; default :func:`default_axes`.
    goal_orientation : array_like, shape (4,), optional
        Quaternion (x, y, z, w) to hold at the goal; stored normalised.
    space : {'task', 'joint', 'pose'}
        What the axes are: task-space positions, joints (``axes`` are the joint names) or
        positions and the rotation vector relative to ``goal_orientation``.
    report : dict, optional
        Training report.
    certificate : Certificate, optional
        The stability proof; ``certified`` is True only if it proves this field.
    safety_filter : SafetyFilter, optional
        When given, the executed field is the filter's v_safe of the learned field
        (:mod:`~stable_vf_ros.core.safety`): :meth:`velocity` and :meth:`velocity_at` return
        it, :meth:`learned_velocity` the network alone. Needs the quadratic candidate.
    demonstrated_speed : float, optional
        Fastest demonstrated speed (norm of the velocity over all axes), ``units`` per
        second; the generator's hard speed cap is a multiple of it. Default (files written
        before it was stored): the network's output scale, the RMS demonstrated speed, which
        is never above the fastest, so the cap only gets stricter.
    """

    def __init__(self, elm: ExtremeLearningMachine,
                 lyapunov_matrix: ArrayLike | CertifiableCandidate, goal: ArrayLike,
                 workspace: Workspace, *, frame_id: str = '',
                 units: str = 'm', axes: Sequence[str] | None = None,
                 goal_orientation: ArrayLike | None = None,
                 report: dict[str, Any] | None = None,
                 certificate: Certificate | None = None,
                 safety_filter: SafetyFilter | None = None, space: str = 'task',
                 demonstrated_speed: float | None = None) -> None:
        self.elm = elm
        n_dims = elm.n_dims
        self.goal = np.array(goal, dtype=float).reshape(-1)
        if self.goal.shape != (n_dims,) or workspace.n_dims != n_dims:
            raise ValueError(f'goal {self.goal.shape} and workspace ({workspace.n_dims}-D) '
                             f'must match the {n_dims}-D network')
        if hasattr(lyapunov_matrix, 'kind'):
            candidate: CertifiableCandidate = lyapunov_matrix  # type: ignore[assignment]
            if not np.array_equal(candidate.goal, self.goal):
                raise ValueError(f'the Lyapunov candidate is centred at {candidate.goal}, '
                                 f'the goal is {self.goal}')
        else:
            matrix = np.array(lyapunov_matrix, dtype=float)
            if matrix.shape != (n_dims, n_dims):
                raise ValueError(f'P must have shape ({n_dims}, {n_dims}), got {matrix.shape}')
            candidate = QuadraticLyapunov(matrix, self.goal)
        self.lyapunov = candidate
        self.lyapunov_matrix = np.array(candidate.P, dtype=float)
        self.workspace = workspace
        self.frame_id = str(frame_id)
        self.units = str(units)
        self.axes, self.goal_orientation = validated_metadata(n_dims, axes, goal_orientation)
        if space not in SPACES:
            raise ValueError(f'space must be one of {SPACES}, got {space!r}')
        self.space = space
        self.demonstrated_speed = checked_scale(
            elm.output_scale if demonstrated_speed is None else demonstrated_speed,
            'demonstrated_speed')
        self.report: dict[str, Any] = dict(report or {})
        if safety_filter is not None and (
                candidate.kind not in RADIAL_KINDS
                or (safety_filter.candidate is not None
                    and safety_filter.candidate is not candidate)
                or (safety_filter.candidate is None and candidate.kind != 'quadratic')
                or not np.array_equal(safety_filter.P, self.lyapunov_matrix)
                or not np.array_equal(safety_filter.goal, self.goal)
                or not np.array_equal(safety_filter.low, workspace.low)
                or not np.array_equal(safety_filter.high, workspace.high)):
            raise ValueError('the safety filter must use this model\'s candidate (one of '
                             f'{RADIAL_KINDS}), goal and workspace')
        self._safety_filter = safety_filter
        self._prepare_fast_path()
        if safety_filter is not None:
            at_goal = self._learned(self.goal[None])[0]
            tolerance = 1e-9 * max(1.0, float(np.abs(at_goal).max()))
            if np.abs(safety_filter.goal_velocity - at_goal).max() > tolerance:
                # v_safe(x*) = 0 (continuity at the goal) needs exactly the field's v(x*).
                raise ValueError(f'safety_filter.goal_velocity {safety_filter.goal_velocity} '
                                 f'is not the field\'s v(x*) = {at_goal}')
        self.certificate = certificate

    # --- evaluation -----------------------------------------------------------------------
    def _prepare_fast_path(self) -> None:
        """Precompute v(x) = c0 + C/2 tanh(A/2 x + b/2), the sigmoid folded into tanh."""
        a_matrix, b_vector, c_matrix = self.elm.affine_form()
        self._a_half = np.ascontiguousarray(0.5 * a_matrix)
        self._b_half = np.ascontiguousarray(0.5 * b_vector)
        self._c_half = np.ascontiguousarray(0.5 * c_matrix)
        self._c_offset = self._c_half.sum(axis=1)
        self._hidden_buffer = np.empty(self.elm.n_hidden)
        self._fused = (None if self._safety_filter is None
                       else fused_filter(self._safety_filter, self._c_half, self._c_offset))
        if self._fused is not None:
            self._hidden_buffer = self._fused.hidden

    @property
    def safety_filter(self) -> SafetyFilter | None:
        """The run-time safety filter the executed field applies (None: the network alone)."""
        return self._safety_filter

    @property
    def n_dims(self) -> int:
        """Dimension d of the state."""
        return self.elm.n_dims

    @property
    def workspace_low(self) -> NDArray[np.float64]:
        """Lower corner of Omega, shape (n_dims,)."""
        return self.workspace.low

    @property
    def workspace_high(self) -> NDArray[np.float64]:
        """Upper corner of Omega, shape (n_dims,)."""
        return self.workspace.high

    @property
    def certificate(self) -> Certificate | None:
        """The stability proof stored with the model (None: never certified)."""
        return self._certificate

    @certificate.setter
    def certificate(self, certificate: Certificate | None) -> None:
        if certificate is not None and not isinstance(certificate, Certificate):
            raise TypeError(f'certificate must be a Certificate, got {type(certificate)!r}')
        self._certificate = certificate
        # Verified once here, not on every access: it hashes the whole field.
        self._certified = bool(certificate is not None and certificate.certified
                               and certificate.field_digest == self.field_digest())

    @property
    def certified(self) -> bool:
        """True only if the stored certificate proves *this* field stable on Omega.

        The certificate carries the digest of the field it proved (:meth:`field_digest`): a
        file whose weights, P, goal or Omega were edited afterwards is not certified, whatever
        its flag says. Checked when the certificate is attached or loaded.
        """
        return self._certified

    def certificate_statement(self) -> str:
        """One line on the stability guarantee, in full: for reports and diagnostics."""
        certificate = self._certificate
        if certificate is None:
            return 'NOT certified: no certificate (certify is false)'
        if certificate.certified and not self._certified:
            return ('NOT certified: the certificate is about another field (the model was '
                    'changed after it was proven)')
        return certificate.statement

    def certificate_brief(self) -> str:
        """One short line on the stability guarantee, for logs (in full: certificate_statement)."""
        certificate = self._certificate
        if certificate is None:
            return 'none (certify is false)'
        if certificate.certified and not self._certified:
            return 'NOT valid (proven for another field: the model was changed after it)'
        return certificate.brief(self.state_units)

    @property
    def state_units(self) -> str:
        """Return the unit of distances in the state, for messages (a pose state mixes two)."""
        return f'{self.units} and rad' if self.space == 'pose' else self.units

    def field_digest(self) -> str:
        """Return the sha256 of everything that defines the field, P, x* and Omega."""
        canonical = json.dumps(self._field_content(), sort_keys=True, separators=(',', ':'),
                               allow_nan=False)
        return hashlib.sha256(canonical.encode('utf-8')).hexdigest()

    def _points(self, x: ArrayLike) -> tuple[NDArray[np.float64], bool]:
        points = np.asarray(x, dtype=float)
        single = points.ndim == 1
        if single:
            points = points[None, :]
        if points.ndim != 2 or points.shape[1] != self.n_dims:
            raise ValueError(f'expected points of shape ({self.n_dims},) or (n, {self.n_dims}), '
                             f'got {np.shape(x)}')
        return points, single

    def velocity(self, x: ArrayLike) -> NDArray[np.float64]:
        """Evaluate the executed field, ``units`` per second: v(x), or v_safe(x) with a filter.

        Parameters
        ----------
        x : array_like, shape (n, n_dims) or (n_dims,)

        Returns
        -------
        ndarray, shape (n, n_dims) or (n_dims,)
        """
        points, single = self._points(x)
        result = self._learned(points)
        if self.safety_filter is not None:
            result = self.safety_filter.apply(points, result)
        return result[0] if single else result

    def learned_velocity(self, x: ArrayLike) -> NDArray[np.float64]:
        """Evaluate the network's v(x) alone (what the grid certificate is about).

        Shapes as :meth:`velocity`.
        """
        points, single = self._points(x)
        result = self._learned(points)
        return result[0] if single else result

    def _learned(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        hidden = np.tanh(points @ self._a_half.T + self._b_half)
        return hidden @ self._c_half.T + self._c_offset

    def velocity_at(self, point: NDArray[np.float64]) -> NDArray[np.float64]:
        """Fast executed field for one point of shape (n_dims,) (float array, not validated).

        Uses a preallocated hidden buffer: not thread-safe, a few microseconds per call (the
        safety filter, when present, adds its check).
        """
        buffer = self._hidden_buffer
        np.dot(self._a_half, point, out=buffer)
        buffer += self._b_half
        np.tanh(buffer, out=buffer)
        if self._fused is not None:
            return self._fused(point)
        return np.dot(self._c_half, buffer) + self._c_offset

    def jacobian(self, x: ArrayLike) -> NDArray[np.float64]:
        """dv/dx of the learned field.

        Parameters
        ----------
        x : array_like, shape (n, n_dims) or (n_dims,)

        Returns
        -------
        ndarray, shape (n, n_dims, n_dims) or (n_dims, n_dims)
        """
        points, single = self._points(x)
        result = self.elm.jacobian(points)
        return result[0] if single else result

    def lyapunov_value(self, x: ArrayLike) -> NDArray[np.float64]:
        """L(x) of the model's candidate (``L_P`` for the quadratic), shape (n,) or scalar."""
        points, single = self._points(x)
        values = self.lyapunov.value(points)
        return values[0] if single else values

    def lyapunov_gradient(self, x: ArrayLike) -> NDArray[np.float64]:
        """Grad L(x), shape (n, n_dims) or (n_dims,)."""
        points, single = self._points(x)
        values = self.lyapunov.gradient(points)
        return values[0] if single else values

    # --- file -----------------------------------------------------------------------------
    def _field_content(self) -> dict[str, Any]:
        """Return the content defining the field, P, x* and Omega (what a certificate proves)."""
        elm = self.elm
        extra = ({} if self.safety_filter is None
                 else {'safety_filter': self.safety_filter.to_content()})
        return to_plain({
            'n_dims': self.n_dims,
            'n_hidden': elm.n_hidden,
            'goal': self.goal,
            'workspace': self.workspace.to_dict(),
            'normalisation': {'input_offset': elm.input_offset, 'input_scale': elm.input_scale,
                              'output_scale': elm.output_scale},
            'elm': {'activation': 'logistic', 'input_weights': elm.input_weights,
                    'biases': elm.biases, 'output_weights': elm.output_weights},
            'lyapunov': self.lyapunov.to_content(),
            **extra,
        })

    def to_content(self) -> dict[str, Any]:
        """Return the ``content`` object of the model file (plain Python types)."""
        return {
            **self._field_content(),
            **to_plain({
                'frame_id': self.frame_id,
                'units': self.units,
                'axes': list(self.axes),
                'space': self.space,
                'demonstrated_speed': self.demonstrated_speed,
                'goal_orientation': self.goal_orientation,
                'report': self.report,
                'certificate': (None if self._certificate is None
                                else self._certificate.to_dict()),
            }),
        }

    def save(self, path: str | os.PathLike[str], *, overwrite: bool = False,
             signing_key: bytes | None = None) -> pathlib.Path:
        """Write the model file atomically (:func:`~stable_vf_ros.core.files.staged_path`).

        Parameters
        ----------
        path : path
            The model file.
        overwrite : bool
            Replace an existing file.
        signing_key : bytes, optional
            Sign the file with HMAC-SHA256 (:mod:`stable_vf_ros.core.signing`).

        Raises
        ------
        FileExistsError
            If ``path`` exists and ``overwrite`` is False.
        """
        document = _document(self.to_content())
        if signing_key is not None:
            document['signature'] = signing.signature(document['sha256'], signing_key)
        text = json.dumps(document, sort_keys=True, allow_nan=False)
        return write_text_atomically(path, text, overwrite=overwrite)

    @classmethod
    def from_content(cls, content: dict[str, Any],
                     version: int = FORMAT_VERSION) -> StableVectorField:
        """Rebuild a model from a file's ``content`` (raises ValueError/KeyError if malformed).

        ``version`` 1 files carry a quadratic candidate only.
        """
        n_dims, n_hidden = int(content['n_dims']), int(content['n_hidden'])
        norm, weights = content['normalisation'], content['elm']
        expected = {
            'goal': (content['goal'], (n_dims,)),
            'workspace.low': (content['workspace']['low'], (n_dims,)),
            'workspace.high': (content['workspace']['high'], (n_dims,)),
            'normalisation.input_offset': (norm['input_offset'], (n_dims,)),
            'elm.input_weights': (weights['input_weights'], (n_hidden, n_dims)),
            'elm.biases': (weights['biases'], (n_hidden,)),
            'elm.output_weights': (weights['output_weights'], (n_dims, n_hidden)),
        }
        arrays = {name: checked_array(value, shape, name)
                  for name, (value, shape) in expected.items()}
        elm = ExtremeLearningMachine(
            input_offset=arrays['normalisation.input_offset'],
            input_scale=checked_scale(norm['input_scale'], 'normalisation.input_scale'),
            input_weights=arrays['elm.input_weights'], biases=arrays['elm.biases'],
            output_weights=arrays['elm.output_weights'],
            output_scale=checked_scale(norm['output_scale'], 'normalisation.output_scale'))
        stored_candidate = content['lyapunov']
        if version == 1 and (not isinstance(stored_candidate, dict)
                             or stored_candidate.get('type') != 'quadratic'):
            raise ValueError('version 1 files have a quadratic Lyapunov candidate only')
        candidate = candidate_from_content(stored_candidate, arrays['goal'])
        orientation = content.get('goal_orientation')
        stored = content.get('certificate')
        certificate = None if stored is None else Certificate.from_dict(stored)
        workspace = Workspace(arrays['workspace.low'], arrays['workspace.high'])
        safety_filter = None
        if 'safety_filter' in content:
            if version < 3 or candidate.kind not in RADIAL_KINDS:
                raise ValueError('a safety filter needs a version 3 file and a candidate of '
                                 f'the kinds {RADIAL_KINDS}')
            safety_filter = SafetyFilter.from_content(
                content['safety_filter'], candidate.P, arrays['goal'], workspace.low,
                workspace.high, candidate=None if candidate.kind == 'quadratic' else candidate)
        return cls(elm, candidate, arrays['goal'], workspace,
                   frame_id=content['frame_id'], units=content['units'], axes=content['axes'],
                   goal_orientation=None if orientation is None else checked_array(
                       orientation, (4,), 'goal_orientation'),
                   report=content.get('report') or {}, certificate=certificate,
                   safety_filter=safety_filter, space=content.get('space', 'task'),
                   demonstrated_speed=content.get('demonstrated_speed'))


def _document(content: dict[str, Any]) -> dict[str, Any]:
    """Return the whole file object, checksum included."""
    return {'format': FORMAT_TAG, 'version': FORMAT_VERSION, 'content': content,
            'sha256': _checksum(FORMAT_TAG, FORMAT_VERSION, content)}


def _checksum(tag: Any, version: Any, content: Any) -> str:
    canonical = json.dumps({'format': tag, 'version': version, 'content': content},
                           sort_keys=True, separators=(',', ':'), allow_nan=False)
    return hashlib.sha256(canonical.encode('utf-8')).hexdigest()


def validated_metadata(n_dims: int, axes: Sequence[str] | None,
                       goal_orientation: ArrayLike | None) -> tuple[
                           tuple[str, ...], NDArray[np.float64] | None]:
    """Check axis names and goal orientation; return them with defaults applied.

    Returns
    -------
    axes : tuple of str, length n_dims
        ``axes`` or :func:`default_axes`.
    goal_orientation : ndarray, shape (4,), or None
        The quaternion (x, y, z, w) normalised to unit length.

    Raises
    ------
    ValueError
        If the axes are not ``n_dims`` distinct names or the quaternion is not a non-zero
        finite 4-vector.
    """
    names = default_axes(n_dims) if axes is None else tuple(str(a) for a in axes)
    if len(names) != n_dims or len(set(names)) != n_dims:
        raise ValueError(f'axes must be {n_dims} distinct names, got {names}')
    if goal_orientation is None:
        return names, None
    quaternion = np.array(goal_orientation, dtype=float).reshape(-1)
    try:
        if quaternion.shape != (4,):
            raise ValueError('not 4 values')
        return names, normalized(quaternion)
    except ValueError:
        raise ValueError(f'goal_orientation must be a non-zero finite quaternion (x, y, z, w), '
                         f'got {goal_orientation!r}') from None


def load_model(path: str | os.PathLike[str], *,
               signature_key: bytes | None = None) -> StableVectorField:
    """Read a model file written by :meth:`StableVectorField.save`.

    Memory is proportional to the content: a file over :data:`MAX_FILE_BYTES` is refused by
    its size before it is read, the JSON bounds are checked in chunks before it is parsed,
    and the field is evaluated in batches.

    Parameters
    ----------
    path : path
        The model file.
    signature_key : bytes, optional
        Require a valid HMAC-SHA256 signature by this key (:mod:`stable_vf_ros.core.signing`).

    Raises
    ------
    ModelFileError
        Naming the file, if it is missing, too large, not JSON (e.g. truncated) or beyond the
        JSON bounds, not a stable_vf_ros model file, of another version, fails its checksum or
        the required signature, has inconsistent fields or shapes, or if the memory to load it
        is lacking (``MemoryError``).
    """
    source = pathlib.Path(path)
    try:
        return _load_model(source, signature_key)
    except MemoryError:
        raise ModelFileError(f'{source}: out of memory while loading the model file') from None


def _load_model(source: pathlib.Path, signature_key: bytes | None) -> StableVectorField:
    """:func:`load_model` but for the translation of ``MemoryError``."""
    document = _parse_json(_read_model_bytes(source), source)
    if not isinstance(document, dict) or document.get('format') != FORMAT_TAG:
        found = document.get('format') if isinstance(document, dict) else type(document).__name__
        raise ModelFileError(f'{source}: not a stable_vf_ros model file (format tag {found!r}, '
                             f'expected {FORMAT_TAG!r}): a file from elsewhere?')
    version = document.get('version')
    if version not in READABLE_VERSIONS or isinstance(version, bool):
        raise ModelFileError(f'{source}: model file version {version!r}, this software reads '
                             f'versions {", ".join(map(str, READABLE_VERSIONS))}')
    content = document.get('content')
    if not isinstance(content, dict):
        raise ModelFileError(f'{source}: model file has no content object')
    try:
        checksum = _checksum(document['format'], document['version'], content)
    except (ValueError, RecursionError) as error:
        raise ModelFileError(f'{source}: content is not canonical JSON: {error}') from None
    if document.get('sha256') != checksum:
        raise ModelFileError(f'{source}: checksum mismatch (file corrupt or edited): stored '
                             f'{document.get("sha256")!r}, computed {checksum!r}')
    if signature_key is not None:
        problem = signing.verify(document.get('signature'), checksum, signature_key)
        if problem:
            raise ModelFileError(f'{source}: refused: a signature by the required key is '
                                 f'needed, and {problem}')
    try:
        with np.errstate(all='ignore'):  # overflow is caught by the finiteness check below
            model = StableVectorField.from_content(content, int(version))
    except (KeyError, TypeError, ValueError, ArithmeticError, IndexError,
            AttributeError, np.linalg.LinAlgError) as error:
        detail = f'missing field {error}' if isinstance(error, KeyError) else str(error)
        raise ModelFileError(f'{source}: inconsistent model file: {detail}') from None
    _check_field_is_finite(model, source)
    return model


def _read_model_bytes(source: pathlib.Path) -> bytes:
    """Return the file's bytes; a file over :data:`MAX_FILE_BYTES` is refused unread."""
    try:
        size = source.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ModelFileError(f'{source}: {size} bytes is too large for a model file '
                                 f'(limit {MAX_FILE_BYTES})')
        with source.open('rb') as stream:
            # Never more than the limit, also from a file that grew or a device (size 0).
            data = stream.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise ModelFileError(f'{source}: model file does not exist') from None
    except OSError as error:
        raise ModelFileError(f'{source}: cannot read model file: {error}') from None
    if len(data) > MAX_FILE_BYTES:
        raise ModelFileError(f'{source}: more than {MAX_FILE_BYTES} bytes is too large for a '
                             f'model file (limit {MAX_FILE_BYTES})')
    return data


class _ConstantError(ValueError):
    """A non-standard JSON constant (NaN, Infinity)."""


def _no_constant(literal: str) -> Any:
    raise _ConstantError(f'{literal} is not JSON')


def _parse_json(data: bytes, source: pathlib.Path) -> Any:
    """``json.loads`` of UTF-8 ``data`` within the JSON bounds; ModelFileError otherwise.

    The caller passes its only reference to ``data``: it is freed once decoded.
    """
    try:
        check_json_bounds(data, max_depth=MAX_JSON_DEPTH, max_number_chars=MAX_NUMBER_CHARS,
                          max_items=MAX_JSON_ITEMS)
        text = data.decode('utf-8')
    except JsonBoundsError as error:
        raise ModelFileError(f'{source}: not a model file: {error}') from None
    except UnicodeDecodeError as error:
        raise ModelFileError(f'{source}: cannot read model file: {error}') from None
    del data
    try:
        return json.loads(text, parse_constant=_no_constant)
    except _ConstantError as error:
        raise ModelFileError(f'{source}: not a model file: {error}') from None
    except (json.JSONDecodeError, RecursionError, ValueError) as error:
        raise ModelFileError(f'{source}: not valid JSON (truncated or corrupt?): {error}') from None


def _check_field_is_finite(model: StableVectorField, source: pathlib.Path) -> None:
    """Check v and L at the goal, the workspace centre and corners, and a bound of dv/dx.

    The points are evaluated in batches of :data:`EVALUATION_BATCH_VALUES` hidden activations,
    so memory does not grow with (points x neurons). The Jacobian is bounded everywhere at
    once instead of evaluated at the points (that costs points x neurons x d^2):
    ``|dv_i/dx_j| <= s / (4 l) sum_r |W_out[i, r]| |W_in[r, j]|``, the logistic's slope being at
    most 1/4 (``s``: output scale, ``l``: input scale).
    """
    low, high = model.workspace_low, model.workspace_high
    points = [model.goal, 0.5 * (low + high)]
    if model.n_dims <= MAX_CORNER_DIMS:
        corners = np.array(np.meshgrid(*zip(low, high, strict=True), indexing='ij'))
        points.extend(corners.reshape(model.n_dims, -1).T)
    else:
        points.extend((low, high))
    where = np.stack(points)
    elm = model.elm
    batch = max(1, EVALUATION_BATCH_VALUES // elm.n_hidden)
    with np.errstate(all='ignore'):
        finite = {
            'velocity': all(np.all(np.isfinite(model.velocity(where[first:first + batch])))
                            for first in range(0, where.shape[0], batch)),
            'jacobian': bool(np.all(np.isfinite(
                elm.output_scale / (4.0 * elm.input_scale)
                * (np.abs(elm.output_weights) @ np.abs(elm.input_weights))))),
            'lyapunov': all(np.all(np.isfinite(model.lyapunov_value(where[first:first + batch])))
                            for first in range(0, where.shape[0], batch))}
    for name, is_finite in finite.items():
        if not is_finite:
            raise ModelFileError(f'{source}: inconsistent model file: the field ({name}) is not '
                                 'finite at the goal / workspace centre / corners (fields '
                                 'normalisation, elm, lyapunov)')
