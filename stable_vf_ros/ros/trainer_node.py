"""The trainer: ``ros2 run stable_vf_ros trainer --ros-args -p bags:=[...] ...``.

One shot, named ``stable_vf_trainer`` for its parameters: it reads the parameters of
:class:`~stable_vf_ros.trainer.config.TrainerConfig` (defaults in ``config/trainer.yaml``)
from the command line (``-p``, ``--params-file``), trains through
:func:`~stable_vf_ros.trainer.pipeline.train_from_recordings`, logs progress with the ROS
logger, writes the model and the report, and exits. It never talks to other nodes, so it does
not join the DDS graph: no participant, no sockets, no shared-memory segments to leave behind
when it is killed.

Exit codes: 0 model written; 2 bad parameters or unusable recordings (one error line says
which); 3 training finished but the stability certificate failed (nothing written); 1 anything
else (the traceback is logged at debug level); 130 interrupted.

Interrupts: the handler of :mod:`~stable_vf_ros.trainer.interrupts` is installed before the
first log line (``started (pid N)``), which comes before the learner (numpy, scipy) loads. From
that line on, every SIGINT / SIGTERM ends the run with exit 130 and nothing written, until the
commit of the staged outputs begins; one from then on is ignored (exit 0, the model written). A
SIGINT before the handler exists is lost when the process inherited SIGINT ignored (a
background job of a non-interactive shell): the kernel discards it.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback
from collections.abc import Sequence
from typing import TYPE_CHECKING

import rclpy

from stable_vf_ros.ros.process import RosStartError, ros_process
from stable_vf_ros.trainer import interrupts

if TYPE_CHECKING:
    from stable_vf_ros.trainer.pipeline import TrainerConfig

NODE_NAME = 'stable_vf_trainer'
EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT, EXIT_NOT_CERTIFIED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
# Parameters rclpy or the middleware read themselves, not trainer parameters.
_FOREIGN_PARAMETERS = ('use_sim_time', 'qos_overrides.')


class Trainer:
    """Reads the trainer parameters from a command line and runs one training.

    Parameters
    ----------
    argv : sequence of str
        The command line with its ``--ros-args``; a parameter it sets that the trainer does
        not know is an error (a misspelt parameter must not be ignored silently).
    """

    def __init__(self, argv: Sequence[str]) -> None:
        self.logger = rclpy.logging.get_logger(NODE_NAME)
        self._argv = list(argv)

    def read_config(self) -> TrainerConfig:
        """Return the parameters as a checked config (raises ConfigError naming a bad one)."""
        from stable_vf_ros.ros.parameters import ParameterError, command_line_parameters
        from stable_vf_ros.trainer.pipeline import ConfigError, TrainerConfig, parameter_defaults

        try:
            values = command_line_parameters(self._argv, NODE_NAME)
        except ParameterError as error:
            raise ConfigError(str(error)) from None
        declared = parameter_defaults()
        unknown = sorted(name for name in values
                         if name not in declared and not name.startswith(_FOREIGN_PARAMETERS))
        if unknown:
            raise ConfigError(f'unknown parameter(s) {", ".join(unknown)}; the trainer takes '
                              f'{", ".join(declared)}')
        return TrainerConfig.from_parameters(
            {name: value for name, value in values.items() if name in declared})

    def run(self) -> int:
        """Train once; log one clear line on failure. Returns the process exit code."""
        # Here, not at the top: the first log line comes before the learner loads.
        from stable_vf_ros.trainer.pipeline import CertificateError, train_from_recordings

        logger = self.logger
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
    # Training runs in this thread: an interrupt raises KeyboardInterrupt here, and staged
    # outputs are removed on the way out (trainer.interrupts: later interrupts wait for that).
    try:
        with ros_process(args):
            logger = rclpy.logging.get_logger(NODE_NAME)
            try:
                for number in (signal.SIGINT, signal.SIGTERM):
                    signal.signal(number, interrupts.handler)
                logger.info(f'started (pid {os.getpid()})')
                return Trainer(sys.argv if args is None else args).run()
            except KeyboardInterrupt:
                logger.warning('interrupted: no model written')
                return EXIT_INTERRUPTED
    except RosStartError as error:
        print(f'[{NODE_NAME}] cannot start: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:  # while rclpy starts or stops, before the first log line
        print(f'[{NODE_NAME}] interrupted: no model written', file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == '__main__':
    sys.exit(main())
