"""Knowledge transfer in deep RL through a learned, RL-specific CycleGAN correspondence."""

__version__ = "0.1.0"
