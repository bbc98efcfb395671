// endo::guidewire — what the guidewire module offers.
//
//   rod.h     RodModel / RodState / rod_step: discrete elastic rod (Bergou et al. 2008)
//             with implicit Euler (seed 0 eq. 5), sheath driving, ContactSet interface,
//             energies and derivatives, look-ahead prediction (seed 0 II.D).
//   device.h  device presets (assets/devices/*.yaml) and their discretisation.
//   spline.h  cardinal / Hermite splines (seed 0 eq. 1) and arclength resampling.
#pragma once

#include "engine/guidewire/device.h"
#include "engine/guidewire/rod.h"
#include "engine/guidewire/spline.h"
