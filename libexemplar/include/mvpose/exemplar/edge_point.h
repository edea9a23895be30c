// The edge-point type shared by scene features, exemplars and the tree file.
#pragma once

#include <cstdint>

namespace mvpose::exemplar {

// Default number of orientation bins over [0, pi) (method/exemplar.md §4
// leaves it open; docs/exemplar.md explains the choice).
inline constexpr int kDefaultOrientationBins = 8;
// Marks "no edge" in per-pixel bin images.
inline constexpr std::uint8_t kNoEdge = 255;

// One oriented edge point. Scene edges use image coordinates of the scaled
// image; exemplar points are offsets in exemplar pixels from the exemplar
// origin (the projected torso centre), x right, y down. `bin` is the
// orientation bin of the edge normal (intensity-gradient direction) modulo
// pi: floor(angle / (pi / bins)).
struct EdgePoint {
  std::int16_t x = 0;
  std::int16_t y = 0;
  std::uint8_t bin = 0;
  std::uint8_t reserved = 0;  // keeps the file layout explicit (6 bytes)

  friend bool operator==(const EdgePoint&, const EdgePoint&) = default;
};
static_assert(sizeof(EdgePoint) == 6, "EdgePoint is part of the tree file layout");

}  // namespace mvpose::exemplar
