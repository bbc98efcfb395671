# 0.014" (0.36 mm) micro guidewire (neuro/coronary class): thin nitinol core, very soft
# straight-shapeable tip, here shipped with a small 30° angle. Units: mm, GPa, degrees.
name: micro_014
length_mm: 1900
outer_diameter_mm: 0.36
core_radius_mm: 0.10
tip_radius_mm: 0.04
tip_length_mm: 40
youngs_modulus_GPa: 60
tip_youngs_modulus_GPa: 60
poisson_ratio: 0.33
density_kg_m3: 6450
tip_shape: angled
tip_angle_deg: 30
tip_bend_radius_mm: 3
tip_straight_length_mm: 1
friction: 0.08
friction_velocity_mm_s: 1
damping_mass_per_s: 5
damping_stiffness_s: 0.00001
torsional_drag_Nms_per_m: 0
