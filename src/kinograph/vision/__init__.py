"""Vision stage: RGB-D demonstration -> feature trajectories -> rigid clusters -> per-part 6-DOF
pose tracks (the paper's D_v, after Pillai, Walter & Teller, RSS 2014), and the AprilTag
ground-truth path. See docs/vision.md."""

from kinograph.vision.config import VisionConfig
from kinograph.vision.pipeline import Part, Perception, Rejected, analyse, perceive, track_frames

__all__ = ["VisionConfig", "Part", "Perception", "Rejected", "analyse", "perceive", "track_frames"]
