// Coupling stiffness against the haptic stability limits (VERIFICATION.md G).
//
// One-DOF haptic device of mass m and physical damping b rendering a virtual
// wall of stiffness K and virtual damping B, sampled every T with a zero-order
// hold (Colgate & Schenkel 1997, "Passivity of a class of sampled-data systems:
// application to haptic interfaces", J Robotic Systems 14(1):37):
//   - passivity: b > K T/2 + |B|, so K_max = 2 (b − |B|)/T;
//   - exact stability of the sampled loop (Gil, Avello, Rubio & Flórez 2004,
//     "Stability analysis of a 1 DOF haptic interface using the Routh–Hurwitz
//     criterion", IEEE TCST 12(4):583): the device m ẍ + b ẋ = u with u held
//     over each period, u_k = −K x_k − B (x_k − x_{k−1})/T. With a = b/m and
//     e = exp(−aT) the exact ZOH discretisation is
//         x_{k+1} = x_k + (1 − e)/a · v_k + (T − (1 − e)/a)/(m a) · u_k
//         v_{k+1} = e v_k + (1 − e)/(m a) · u_k,
//     so the state (x_k, v_k, x_{k−1}) evolves by a 3×3 matrix M(K); the loop
//     is stable while its spectral radius is < 1, and K_max is where it
//     reaches 1 (found by bisection; the stable set is [0, K_max)).
// Design-time functions (they may allocate); not for the 1 ms step.
#pragma once

namespace endo::contact {

// 2 (b − |B|)/T (N/m); 0 when |B| ≥ b.
double passivity_max_stiffness(double device_damping, double virtual_damping, double period);

// Spectral radius of the sampled closed loop (see above).
double sampled_loop_spectral_radius(double mass, double device_damping, double stiffness, double virtual_damping,
                                    double period);

// Largest K with spectral radius < 1 (relative precision 1e-12). Returns 0 for
// non-positive mass, damping or period.
double sampled_stability_max_stiffness(double mass, double device_damping, double virtual_damping, double period);

}  // namespace endo::contact
