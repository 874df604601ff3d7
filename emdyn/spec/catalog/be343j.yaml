# Parker Hannifin BE343J brushless servo motor, as given in the seed paper's Table II
# (vendor data). Torque constant is per ampere peak; the seed uses both constants as-is.
format: emdyn-motor/1
name: BE343J
vendor: Parker Hannifin
source: seed paper, Table II
peak_current: 32.2 A
Ka: 0.468 V/(rad/s)        # voltage (back-EMF) constant
Kb: 0.402 N*m/A            # torque constant
Ra: 0.96 ohm
La: 15.09 mH
damping: 1.2e-2 N*m/krpm   # viscous damping, motor side
static_friction: 2.9e-2 N*m
bus_voltage: 340 V         # maximum bus voltage
rotor_inertia: 7.1e-5 kg*m^2
mass: 4.3 kg
