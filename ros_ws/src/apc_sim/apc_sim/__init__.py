"""apc_sim: MuJoCo simulation of the amphibious quadruped (B1-class legs + four thigh thrusters)."""
