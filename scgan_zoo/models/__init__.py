"""Plain ``nn.Module`` models (no Lightning in here) and the model registry.

Importing this package imports the model modules, which registers their zoo names.
"""

from scgan_zoo.models.constant_velocity import ConstantVelocity
from scgan_zoo.models.critics import SceneCompliantCritic, TrajectoryCritic
from scgan_zoo.models.gan import SCGAN, BaselineGAN, GANModel
from scgan_zoo.models.generator import TrajectoryGenerator
from scgan_zoo.models.rasterizer import TrajectoryRasterizer
from scgan_zoo.models.registry import create_model, is_model, list_models, list_pretrained, register_model
from scgan_zoo.models.social import SocialGAN, SocialGANCritic, SocialGANGenerator, SocialLSTM

__all__ = [
    "SCGAN",
    "ConstantVelocity",
    "BaselineGAN",
    "GANModel",
    "SceneCompliantCritic",
    "TrajectoryCritic",
    "SocialGAN",
    "SocialGANCritic",
    "SocialGANGenerator",
    "SocialLSTM",
    "TrajectoryGenerator",
    "TrajectoryRasterizer",
    "create_model",
    "is_model",
    "list_models",
    "list_pretrained",
    "register_model",
]
