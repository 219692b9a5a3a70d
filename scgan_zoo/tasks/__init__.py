"""LightningModules (thin tasks over the plain ``nn.Module``s of `scgan_zoo.models`)."""

from scgan_zoo.tasks.base import ForecastEvaluation, ForecastTask
from scgan_zoo.tasks.gan import NonFiniteLossError, TrajectoryGAN
from scgan_zoo.tasks.predict_writer import PredictionWriter, read_predictions
from scgan_zoo.tasks.progress import GANProgressBar
from scgan_zoo.tasks.social_lstm import SocialLSTMTask
from scgan_zoo.tasks.submission import (
           AV2SubmissionWriter,
           read_submission,
           score_submission,
           write_submission,
)

__all__ = ["AV2SubmissionWriter", "ForecastEvaluation", "ForecastTask", "GANProgressBar", "NonFiniteLossError", "PredictionWriter", "SocialLSTMTask", "TrajectoryGAN", "read_predictions",
           "read_submission", "score_submission", "write_submission"]
