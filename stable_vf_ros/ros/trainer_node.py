"""ROS 2 adapter of the trainer: ``ros2 run stable_vf_ros trainer --ros-args -p bags:=[...] ...``.

Node ``stable_vf_trainer``, one shot: it declares the parameters of
:class:`~stable_vf_ros.trainer.pipeline.TrainerConfig` (defaults in ``config/trainer.yaml``),
trains through :func:`~stable_vf_ros.trainer.pipeline.train_from_recordings`, logs progress,
writes the model and the report, and exits.

Exit codes: 0 model written; 2 bad parameters or unusable recordings (one error line says
which); 3 training finished but the stability certificate failed (nothing written); 1 anything
else (the traceback is logged at debug level); 130 interrupted.
"""

from __future__ import annotations

import signal
import sys
import traceback
from collections.abc import Sequence
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown

from stable_vf_ros.ros.parameters import ParameterError, declare_settings, override_names
from stable_vf_ros.trainer.pipeline import (
    CertificateError,
    ConfigError,
    TrainerConfig,
    parameter_defaults,
    train_from_recordings,
)

NODE_NAME = 'stable_vf_trainer'
EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT, EXIT_NOT_CERTIFIED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
# Overrides rclpy or the middleware read themselves, not trainer parameters.
_FOREIGN_PARAMETERS = ('use_sim_time', 'qos_overrides.')


class TrainerNode(Node):
    """Declares the trainer parameters and runs one training.

    Parameters
    ----------
    argv : sequence of str
        The command line: parameters it sets that the trainer does not know are an error
        (a misspelt parameter must not be ignored silently).
    **kwargs
        Passed to :class:`rclpy.node.Node`.
    """

    def __init__(self, *, argv: Sequence[str] = (), **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._declare_error = ''
        try:
            self._overridden = override_names(argv, self.get_name())
            self._values = declare_settings(self, TrainerConfig)
        except ParameterError as error:  # reported by read_config, with exit code 2
            self._declare_error = str(error)
            self._overridden, self._values = set(), {}

    def read_config(self) -> TrainerConfig:
        """Return the parameters as a checked config (raises ConfigError naming a bad one)."""
        if self._declare_error:
            raise ConfigError(self._declare_error)
        declared = parameter_defaults()
        unknown = sorted(name for name in self._overridden
                         if name not in declared and not name.startswith(_FOREIGN_PARAMETERS))
        if unknown:
            raise ConfigError(f'unknown parameter(s) {", ".join(unknown)}; the trainer takes '
                              f'{", ".join(declared)}')
        return TrainerConfig.from_parameters(self._values)

    def run(self) -> int:
        """Train once; log one clear line on failure. Returns the process exit code."""
        logger = self.get_logger()
        try:
            outcome = train_from_recordings(self.read_config(), log=logger.info)
        except CertificateError as error:
            logger.error(str(error))
            return EXIT_NOT_CERTIFIED
        except ValueError as error:
            # ConfigError, RecordingError, DemonstrationError, TrainingError: bad input.
            logger.error(str(error))
            return EXIT_BAD_INPUT
        except OSError as error:
            logger.error(f'cannot read or write a file: {error}')
            return EXIT_FAILURE
        except Exception as error:  # one clear line instead of a traceback
            logger.error(f'training failed unexpectedly: {type(error).__name__}: {error} '
                         '(run with --log-level debug for the traceback)')
            logger.debug(traceback.format_exc())
            return EXIT_FAILURE
        if not outcome.model.certified:
            logger.warning(f'{outcome.paths.model} has NO stability certificate (certify is '
                           'false); the generator refuses it unless allow_uncertified is true')
        return EXIT_OK


def main(args: Sequence[str] | None = None) -> int:
    """Run one training as ``ros2 run stable_vf_ros trainer`` does; return the exit code.

    Parameters
    ----------
    args : sequence of str, optional
        Command line (default ``sys.argv``), including ``--ros-args ...``.

    Returns
    -------
    int
        See the module docstring.
    """
    # The node never spins: training runs in this thread, so SIGINT / SIGTERM must raise
    # KeyboardInterrupt here (rclpy's own handler would only shut the context down and let
    # training run on). Staged outputs are removed on the way out.
    # SIGINT explicitly too: a shell without job control starts background jobs with SIGINT
    # ignored, and Python then installs no handler of its own.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        rclpy.init(args=None if args is None else list(args),
                   signal_handler_options=SignalHandlerOptions.NO)
    except Exception as error:  # e.g. a malformed --ros-args or params file
        print(f'[{NODE_NAME}] cannot start: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    node: TrainerNode | None = None
    exit_code = EXIT_FAILURE
    try:
        node = TrainerNode(argv=sys.argv if args is None else args)
        exit_code = node.run()
    except (KeyboardInterrupt, ExternalShutdownException):
        rclpy.logging.get_logger(NODE_NAME).warning('interrupted: no model written')
        exit_code = EXIT_INTERRUPTED
    finally:
        if node is not None:
            node.destroy_node()
        try_shutdown()
    return exit_code


if __name__ == '__main__':
    sys.exit(main())
