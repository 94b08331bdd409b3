"""Pure mathematics of omip-py: SE(3) helpers, the body EKF, the joint models."""
