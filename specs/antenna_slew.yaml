# The model the antenna slew task (antenna_slew_task.yaml) optimizes: the in-plane (x-z) part of specs/antenna.yaml.
#
# Why this reduction is exact for the slew task (specs/antenna_slew_task.yaml): the
# antenna is symmetric about its x-z plane (panels centred on y = 0, diagonal lumped
# inertias, hinges and motor rotors about y), gravity is zero and it starts at rest. A
# torque about hinge2 (y) therefore keeps every coordinate that breaks that symmetry at
# zero for all time: the panels' torsion (tx) and in-plane bending (bz) hinges, the bus's
# y translation and its x and z rotations. What moves is a planar chain: the bus in x, z
# and pitch, hinge2, and the 2 x 9 out-of-plane bending hinges (by). That planar chain is
# this spec -- 22 DOF and 46 states instead of 61 and 125 -- with the full model's own
# numbers, so the optimized input transfers without model error (the test re-simulates it
# on specs/antenna.yaml and checks).
#
# - Floating bus -> planar base: prismatic x, prismatic z (massless carriers), then a
#   revolute about y; in the plane that is the free joint's motion exactly. (Clamping the
#   bus would not be: the panels' 355 kg m^2 about the bus centre dwarf its 96 kg m^2, and
#   the bus pitches back by 5.5 deg during the 30 deg slew.)
# - Panels: the 10 lumped masses (with their rotary inertia) and the 9 by-hinges with
#   their springs and dampers of emdyn.spec.flexible's expansion of antenna.yaml's 4 Hz
#   panels, written out (the expansion's massless tx/bz carriers are dropped: with those
#   hinges at zero they are rigid links of zero mass). tests/test_optimize.py checks these
#   numbers against the expansion and the in-plane natural frequencies against the full
#   model's.
# - Motors and drivers as in antenna.yaml. Motor 2's input here is the plain cosine
#   baseline the optimized input is compared with: V_in = a cos(pi t / T), T = 3 s, then
#   0 V, with a = 1.18688430085701 V calibrated on the full antenna so that hinge2 reaches
#   30 deg at T (a cosine torque is rest-to-rest for a rigid, undamped panel; the driver's
#   back-EMF term leaves hinge2 at -3.4 deg/s at T). It is also the optimizer's warm start.
format: emdyn/1
name: antenna_slew
gravity: [0, 0, 0]

bodies:
  base_x: {mass: 0 kg}
  base_z: {mass: 0 kg}
  bus:
    mass: 400 kg
    shape: {type: box, size: [1.2, 1.2, 1.2]}
  panel1: {mass: 1.3888888888888888 kg, com: [0.0, 0, 0], inertia: {xx: 0.04856481481481482, yy: 0.0023668267032464566, zz: 0.04861682670324646}}
  panel1_n1: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel1_n2: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel1_n3: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel1_n4: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel1_n5: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel1_n6: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel1_n7: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel1_n8: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel1_n9: {mass: 1.3888888888888888 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.04856481481481482, yy: 0.0023668267032464566, zz: 0.04861682670324646}, markers: {p1_tip: [0.20444444444444446, 0, 0]}}
  panel2: {mass: 1.3888888888888888 kg, com: [0.0, 0, 0], inertia: {xx: 0.04856481481481482, yy: 0.0023668267032464566, zz: 0.04861682670324646}}
  panel2_n1: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel2_n2: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel2_n3: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel2_n4: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel2_n5: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel2_n6: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel2_n7: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel2_n8: {mass: 2.7777777777777777 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.09712962962962964, yy: 0.011990169181527207, zz: 0.1044901691815272}}
  panel2_n9: {mass: 1.3888888888888888 kg, com: [0.20444444444444446, 0, 0], inertia: {xx: 0.04856481481481482, yy: 0.0023668267032464566, zz: 0.04861682670324646}, markers: {tip: [0.20444444444444446, 0, 0]}}

joints:
  float_x: {type: prismatic, parent: world, child: base_x, axis: [1, 0, 0]}
  float_z: {type: prismatic, parent: base_x, child: base_z, axis: [0, 0, 1]}
  float_ry: {type: revolute, parent: base_z, child: bus, axis: [0, 1, 0]}
  hinge1:
    type: revolute
    parent: bus
    child: panel1
    axis: [0, 1, 0]
    parent_frame: {position: [0.6, 0, 0]}
    locked: true
  hinge2:
    type: revolute
    parent: panel1_n9
    child: panel2
    axis: [0, 1, 0]
    parent_frame: {position: [0.20444444444444446, 0, 0]}
  panel1_e1_by: {type: revolute, parent: panel1, child: panel1_n1, axis: [0, 1, 0], parent_frame: {position: [0.0, 0, 0]}}
  panel1_e2_by: {type: revolute, parent: panel1_n1, child: panel1_n2, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel1_e3_by: {type: revolute, parent: panel1_n2, child: panel1_n3, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel1_e4_by: {type: revolute, parent: panel1_n3, child: panel1_n4, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel1_e5_by: {type: revolute, parent: panel1_n4, child: panel1_n5, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel1_e6_by: {type: revolute, parent: panel1_n5, child: panel1_n6, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel1_e7_by: {type: revolute, parent: panel1_n6, child: panel1_n7, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel1_e8_by: {type: revolute, parent: panel1_n7, child: panel1_n8, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel1_e9_by: {type: revolute, parent: panel1_n8, child: panel1_n9, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel2_e1_by: {type: revolute, parent: panel2, child: panel2_n1, axis: [0, 1, 0], parent_frame: {position: [0.0, 0, 0]}}
  panel2_e2_by: {type: revolute, parent: panel2_n1, child: panel2_n2, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel2_e3_by: {type: revolute, parent: panel2_n2, child: panel2_n3, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel2_e4_by: {type: revolute, parent: panel2_n3, child: panel2_n4, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel2_e5_by: {type: revolute, parent: panel2_n4, child: panel2_n5, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel2_e6_by: {type: revolute, parent: panel2_n5, child: panel2_n6, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel2_e7_by: {type: revolute, parent: panel2_n6, child: panel2_n7, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel2_e8_by: {type: revolute, parent: panel2_n7, child: panel2_n8, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}
  panel2_e9_by: {type: revolute, parent: panel2_n8, child: panel2_n9, axis: [0, 1, 0], parent_frame: {position: [0.20444444444444446, 0, 0]}}

force_elements:
  panel1_e1_by_k: {type: spring_damper, joint: panel1_e1_by, stiffness: 79868.27191283583 N*m/rad, damping: 31.778575677838514 N*m*s/rad}
  panel1_e2_by_k: {type: spring_damper, joint: panel1_e2_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel1_e3_by_k: {type: spring_damper, joint: panel1_e3_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel1_e4_by_k: {type: spring_damper, joint: panel1_e4_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel1_e5_by_k: {type: spring_damper, joint: panel1_e5_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel1_e6_by_k: {type: spring_damper, joint: panel1_e6_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel1_e7_by_k: {type: spring_damper, joint: panel1_e7_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel1_e8_by_k: {type: spring_damper, joint: panel1_e8_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel1_e9_by_k: {type: spring_damper, joint: panel1_e9_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel2_e1_by_k: {type: spring_damper, joint: panel2_e1_by, stiffness: 79868.27191283583 N*m/rad, damping: 31.778575677838514 N*m*s/rad}
  panel2_e2_by_k: {type: spring_damper, joint: panel2_e2_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel2_e3_by_k: {type: spring_damper, joint: panel2_e3_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel2_e4_by_k: {type: spring_damper, joint: panel2_e4_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel2_e5_by_k: {type: spring_damper, joint: panel2_e5_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel2_e6_by_k: {type: spring_damper, joint: panel2_e6_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel2_e7_by_k: {type: spring_damper, joint: panel2_e7_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel2_e8_by_k: {type: spring_damper, joint: panel2_e8_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}
  panel2_e9_by_k: {type: spring_damper, joint: panel2_e9_by, stiffness: 39934.135956417915 N*m/rad, damping: 15.889287838919257 N*m*s/rad}

motors:
  m1:
    catalog: be343j
    joint: hinge1
    gear: 100
    static_friction: 0
    damping: 0
    driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}
    input: 0 V
  m2:
    catalog: be343j
    joint: hinge2
    gear: 100
    static_friction: 0
    damping: 0
    driver: {type: current_feedback, gain: 100, sense_resistance: 10 ohm}
    input: 1.18688430085701*cos(pi*t/3)*(1 - step(t - 3))
