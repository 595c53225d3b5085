"""The Franka Panda in MuJoCo: the scene of the model shipped in ``gymnasium-robotics``."""
