// endo::haptics — the real-time layer (DESIGN.md "Threads and what they share").
//
//   loop.h            FixedRateLoop<Clock>: 1 kHz absolute-deadline loop, overrun
//                     accounting without catch-up bursts, timing histograms
//   histogram.h       fixed-bucket timing histogram and percentiles
//   device.h          Device interface and DeviceSpec (SI at the boundary)
//   scripted_device.h timed key poses from a text file
//   replay_device.h   a recorded input stream, sample-exact
//   udp_device.h      UDP network device + bridge endpoint (docs/udp-device-protocol.md)
//   udp_bridge.h      ScriptBridge: a scripted-device file played over UDP (endo_udp_bridge)
//   force_safety.h    clamp, ramp-in, slew limit, NaN guard, watchdog
//   exchange.h        TripleBuffer, SpscRing, Mailbox
//   pipeline.h        HapticPipeline: device -> Stepper -> safety -> device, snapshots
#pragma once

#include "haptics/device.h"
#include "haptics/exchange.h"
#include "haptics/force_safety.h"
#include "haptics/histogram.h"
#include "haptics/loop.h"
#include "haptics/pipeline.h"
#include "haptics/replay_device.h"
#include "haptics/scripted_device.h"
#include "haptics/udp_bridge.h"
#include "haptics/udp_device.h"
