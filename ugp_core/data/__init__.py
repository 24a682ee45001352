"""Training and test data: LiDAR simulator, KITTI / nuScenes readers, registration pairs.

Reading datasets needs numpy only; simulating (ugp_core.data.sequence, .raycast,
.dataset_builder) needs open3d (the `sim` extra) and is imported explicitly.

    sequences = split_sequences("data/sim/hdl64", "train")       # or a real KITTI odometry root
    pairs = PairDataset(sequences, distance=10.0, augment=AugmentConfig())
    pair = pairs[0]    # RegistrationPair: source, target, transform (target ~= T @ source)
"""

from ugp_core.data.augment import (
    PAPER_VARIANTS,
    AugmentConfig,
    RobustnessVariant,
    add_clipped_noise,
    apply_variant,
    augment_pair,
    farthest_point_sampling,
)
from ugp_core.data.kitti import KittiSequence
from ugp_core.data.nuscenes import NuScenesSequence, nuscenes_sequences
from ugp_core.data.pairs import LidarSequence, PairDataset, make_pair_indices, relative_transform
from ugp_core.data.registration_pair import RegistrationPair
from ugp_core.data.sensors import SENSORS, SensorModel, get_sensor
from ugp_core.data.splits import KITTI_SPLITS, PRESETS, read_splits, split_sequences

__all__ = [
    "PAPER_VARIANTS",
    "AugmentConfig",
    "RobustnessVariant",
    "add_clipped_noise",
    "apply_variant",
    "augment_pair",
    "farthest_point_sampling",
    "KittiSequence",
    "NuScenesSequence",
    "nuscenes_sequences",
    "LidarSequence",
    "PairDataset",
    "make_pair_indices",
    "relative_transform",
    "RegistrationPair",
    "SENSORS",
    "SensorModel",
    "get_sensor",
    "KITTI_SPLITS",
    "PRESETS",
    "read_splits",
    "split_sequences",
]
