"""emdyn: electromechanical dynamics of mechanisms driven by DC motors.

Implements the method of "Dynamic simulations of electromechanical robotic systems
driven by DC motors" (the seed paper): DC-motor equivalent circuits (seed Eq. 13-15)
and current-feedback drivers (Eq. 23-24) embedded in a recursive relative-coordinate
multibody formulation (Eq. 1-9, 16), integrated as a DAE by BDF + Newton (Eq. 20-21).
"""

__version__ = "0.1.0"
