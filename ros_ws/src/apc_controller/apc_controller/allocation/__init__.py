"""Model-based control: a body-velocity loop and thrust allocation over the legs and thrusters."""
