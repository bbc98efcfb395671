# 0.035" (0.89 mm) J-tip guidewire after stEVE's J-wire preset: tip radius 12.1 mm,
# tip angle 0.4π (72°), 450 mm long. Units: mm, GPa, degrees.
name: j_tip_035
length_mm: 450
outer_diameter_mm: 0.89
core_radius_mm: 0.20
tip_radius_mm: 0.12
tip_length_mm: 30
youngs_modulus_GPa: 60
tip_youngs_modulus_GPa: 60
poisson_ratio: 0.33
density_kg_m3: 6450
tip_shape: j
tip_angle_deg: 72
tip_bend_radius_mm: 12.1
tip_straight_length_mm: 0
friction: 0.1
friction_velocity_mm_s: 1
damping_mass_per_s: 5
damping_stiffness_s: 0.00001
torsional_drag_Nms_per_m: 0
