// NVS (Preferences) for the provisioning settings and the calibration record.
#pragma once

#include <cstddef>
#include <cstdint>

#include "robotkit/console.h"
#include "robotkit/session.h"

namespace board {

class Storage final : public robotkit::CalibrationStore {
 public:
  bool load_settings(robotkit::Settings& settings);
  bool save_settings(const robotkit::Settings& settings);
  void clear_settings();
  // The stored calibration record's size (0: none), copied into out.
  size_t load_calibration(uint8_t* out, size_t capacity);
  bool save(const uint8_t* record, size_t size) override;
};

}  // namespace board
