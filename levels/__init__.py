"""Level estimators of omip-py: features, rigid bodies, joints, segmentation."""
