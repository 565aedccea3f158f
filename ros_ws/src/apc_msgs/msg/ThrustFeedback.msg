# Thrust of each thruster as its ESC reports it: what a healthy rotor at the current speed gives
# (after saturation and rotor lag). A damaged propeller does not show here, as on hardware: faults
# have to be inferred from the motion.
std_msgs/Header header

# LENGTH 4. Thrust [N], order FL, FR, RL, RR.
float64[] thrusts_n
