# Standard 0.035" (0.89 mm) angled nitinol guidewire. Units: mm, GPa, degrees.
# Nitinol core E ≈ 60 GPa, ρ = 6450 kg/m³; a tapered soft distal segment (tip_* fields)
# with a 45° angled tip (arc of radius 5 mm ending 3 mm before the tip).
name: standard_035_angled
length_mm: 1500
outer_diameter_mm: 0.89
core_radius_mm: 0.20
tip_radius_mm: 0.10
tip_length_mm: 50
youngs_modulus_GPa: 60
tip_youngs_modulus_GPa: 60
poisson_ratio: 0.33
density_kg_m3: 6450
tip_shape: angled
tip_angle_deg: 45
tip_bend_radius_mm: 5
tip_straight_length_mm: 3
friction: 0.1
friction_velocity_mm_s: 1
damping_mass_per_s: 5
damping_stiffness_s: 0.00001
torsional_drag_Nms_per_m: 0
