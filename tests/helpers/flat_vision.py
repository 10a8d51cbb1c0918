"""Vision dicts as checkpoints wrote them before each encoder kind had its own config block."""

# The one flat vision dict every checkpoint held before each kind had its own block (fields of both kinds
# in one namespace), as the presets wrote it.
FLAT_VISION = {
    "paper": {"image_size": 224, "patch_size": 14, "width": 768, "depth": 12, "heads": 12, "mlp_ratio": 4.0,
              "pos_grid": 37, "num_registers": 0, "layerscale_init": 1e-05, "norm_eps": 1e-06, "num_views": 2,
              "kind": "vit", "norm_groups": 8, "keypoints": 0, "keypoint_stride": 4},
    "tiny": {"image_size": 64, "patch_size": 8, "width": 96, "depth": 2, "heads": 3, "mlp_ratio": 4.0,
             "pos_grid": 8, "num_registers": 0, "layerscale_init": 0.1, "norm_eps": 1e-06, "num_views": 2,
             "kind": "vit", "norm_groups": 8, "keypoints": 0, "keypoint_stride": 4},
    "cpu": {"image_size": 64, "patch_size": 16, "width": 128, "depth": 1, "heads": 1, "mlp_ratio": 4.0,
            "pos_grid": 1, "num_registers": 0, "layerscale_init": 1e-05, "norm_eps": 1e-06, "num_views": 2,
            "kind": "conv", "norm_groups": 8, "keypoints": 32, "keypoint_stride": 4},
}
