"""Pure control laws of one vehicle: no sockets, no processes, no files but the shipped ANFIS.

Modules
-------
types            shared vocabulary: VehicleState, references, Commands, the AttitudeController protocol
params           the controller's nominal vehicle parameters (SI)
kinematics       ZYX Euler-angle rates ↔ body rates
backstepping     backstepping building blocks: reduced attitude model, integral-backstepping law
position         outer loop: position and altitude control in NED → thrust and attitude reference
attitude         inner loop: Bouabdallah & Siegwart's backstepping attitude law
anfis            first-order Sugeno ANFIS with hybrid learning
anfis_controller inner loop: three trained ANFIS systems, one per attitude channel
fis_io           trained ANFIS saved and loaded (JSON, MATLAB .fis)
mixer            virtual controls U1…U4 ↔ rotor speeds Ω1…Ω4 (plus and PX4 quad-X)
cascade          one vehicle's full cascade: outer loop → inner loop → mixer
"""
