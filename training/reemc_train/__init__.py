"""REEM-C walking: the paper's MDP, two physics backends (MJX, native MuJoCo), PPO, export, eval."""
