"""apc_controller: learning-based adaptive propulsion control (APC) node and its learning code."""
