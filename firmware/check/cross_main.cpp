// Links firmware/lib for a bare-metal Cortex-M4 (no exceptions, no RTTI, newlib-nano) to
// catch host-only assumptions: 64-bit longs, exceptions, iostreams, missing libm symbols.
#include "robotkit/core.h"
#include "robotkit/pendulum.h"

int main() {
  robotkit::PendulumMcu mcu;
  mcu.on_action(0.5, 1000);
  const robotkit::PendulumTick out = mcu.tick(25000, 100, 2048);
  robotkit::StreamScheduler scheduler(25000);
  return scheduler.due(0) && robotkit::bits(out.safety) == 0 ? 0 : 1;
}
