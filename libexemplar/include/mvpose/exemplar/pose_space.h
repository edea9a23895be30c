// The discretised upper-body pose space of the exemplar library
// (method/exemplar.md §1-2, Table A.1 and App. A.1): a grid over 14 joint
// angles (root position and theta_h are not part of it), filtered by the
// linear arm rules and by a collision test of the posed upper body.
//
// A pose is identified by its key: the mixed-radix number of its 14 grid
// indices, the first angle (torso phi) most significant, so that ascending
// keys are the index tuples in lexicographic order:
//   key = ((t * n_head + h) * n_arm + l) * n_arm + r
// for the torso, head, left-arm and right-arm configuration indices.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "mvpose/sq/body.h"
#include "mvpose/sq/pose.h"

namespace mvpose::exemplar {

// One gridded angle: `values` equally spaced values from min_deg to max_deg
// inclusive (values == 1 -> min_deg). Degrees in the options (they mirror
// Table A.1), radians out.
struct AngleGrid {
  double min_deg = 0;
  double max_deg = 0;
  int values = 1;  // 1..255 (indices are stored in one byte)

  double ValueRad(int i) const;
  double StepDeg() const { return values > 1 ? (max_deg - min_deg) / (values - 1) : 0.0; }
};

// A linear arm rule in degrees: allowed iff
//   c_phi*phi_s + c_theta*theta_s + c_psi*psi_s + c_elbow*theta_e + constant >= 0,
// applied only where psi_s > if_psi_above_deg (-infinity: always). Both arms
// use the same rules on their own angles (mirror convention,
// docs/body-model.md).
struct ArmRule {
  std::string name;
  double c_phi = 0, c_theta = 0, c_psi = 0, c_elbow = 0, constant = 0;
  double if_psi_above_deg = -std::numeric_limits<double>::infinity();
};

struct PoseSpaceOptions {
  std::string preset = "custom";  // "tiny", "default", "reference" or "custom"
  AngleGrid torso_phi, torso_theta, torso_psi, head_phi, head_psi;
  // Both arms share these (mirror convention).
  AngleGrid shoulder_phi, shoulder_theta, shoulder_psi, elbow;
  std::vector<ArmRule> arm_rules;
  // Collision filter with sq::CollisionChecker (margin and vertex spacing as
  // in sq::CollisionOptions).
  bool collision_filter = true;
  double collision_margin = 0.1;
  double collision_spacing = 0.02;

  // Presets (the comment in pose_space.cc lists their grids):
  //  "reference": Table A.1 exactly (144 x 6 x 3456^2 ~ 1.03e10 raw) with the
  //     three A.1 rules as printed, line 1 included although it cannot bind.
  //  "default":   all 16 psi_t values, one upright torso, neutral head and a
  //     coarser arm grid (4 x 5 x 5 x 3 per arm) over the Table A.1 ranges;
  //     A.1 line 1 in the guessed form theta_s <= 310 - 1.5 theta_e.
  //  "tiny":      8 psi_t values and 3 x 3 x 3 x 3 arms, for tests.
  // Throws std::invalid_argument for an unknown name.
  static PoseSpaceOptions Preset(const std::string& name);
  // The three App. A.1 rules as printed, and the default's guessed line 1.
  static std::vector<ArmRule> ReferenceArmRules();
  static std::vector<ArmRule> GuessedArmRules();

  // True if every field is in range (grids 1..255 values, min <= max,
  // finite; psi_t spanning less than a full turn; raw size below 2^63;
  // finite rule coefficients; collision margin in [0, 1), spacing > 0);
  // otherwise false and *why names the first offending field.
  bool IsValid(std::string* why = nullptr) const;
  std::string ToJson() const;
  // Throws std::runtime_error naming `source` and the field on bad input
  // (unknown or missing fields, wrong types, invalid options).
  static PoseSpaceOptions FromJson(std::string_view text, std::string_view source);
};

class PoseSpace {
 public:
  // The angles of the pose vector after the root position, in pose_index
  // order (angle i is pose entry 3 + i): torso phi, theta, psi; head phi,
  // theta (a one-value grid at kFixedHeadTheta), psi; left shoulder phi,
  // theta, psi, left elbow; right shoulder phi, theta, psi, right elbow.
  static constexpr int kNumAngles = 14;
  using Indices = std::array<std::uint8_t, kNumAngles>;
  // The pose_index of each of the 14 angles.
  static const std::array<int, kNumAngles>& PoseIndexOfAngle();

  // Throws std::invalid_argument on invalid options or shape.
  PoseSpace(const PoseSpaceOptions& options, const sq::BodyShape& shape);
  ~PoseSpace();
  PoseSpace(PoseSpace&&) noexcept;
  PoseSpace& operator=(PoseSpace&&) noexcept;
  PoseSpace(const PoseSpace&) = delete;
  PoseSpace& operator=(const PoseSpace&) = delete;

  const PoseSpaceOptions& options() const;
  const sq::BodyShape& shape() const;
  const AngleGrid& Grid(int angle) const;   // angle in [0, kNumAngles)
  int NumValues(int angle) const { return Grid(angle).values; }

  std::uint64_t RawSize() const;  // Cartesian product size
  // Mixed radix, first angle most significant. Throws std::out_of_range for
  // an index beyond its grid / a key >= RawSize().
  std::uint64_t Encode(const Indices& idx) const;
  Indices Decode(std::uint64_t key) const;
  // Exemplar frame, torso centre at the origin, theta_h = kFixedHeadTheta.
  sq::UpperBodyPose PoseOf(std::uint64_t key) const;
  // Nearest grid value per angle, by the wrapped angle difference (so psi_t
  // wraps around the circle); the key whether the pose is allowable or not.
  // The pose is canonicalised first (sq::UpperBodyPose::Canonicalize).
  std::uint64_t Snap(const sq::UpperBodyPose& pose_exemplar_frame) const;
  // Shifts the torso heading by `delta_rad` and snaps it to the psi_t grid
  // (method/mvpose.md §3 step 1); the other indices are kept.
  std::uint64_t ShiftHeading(std::uint64_t key, double delta_rad) const;
  // Radians. *rejecting_rule = index of the first violated rule, or -1.
  bool ArmAllowedByRules(double phi_s, double theta_s, double psi_s, double theta_e,
                         int* rejecting_rule = nullptr) const;

  struct Report {
    std::uint64_t raw = 0;
    // Per rule: arm configurations (of one arm's grid) violating it; a
    // configuration may violate several rules.
    std::vector<std::pair<std::string, std::uint64_t>> arm_configs_rejected_by_rule;
    std::uint64_t arm_configs = 0, arm_configs_allowed = 0;  // one arm's grid, by the rules
    // Poses with at least one arm rejected by the rules; poses passing the
    // rules but colliding; the rest.
    std::uint64_t rejected_by_rules = 0, rejected_by_collision = 0, allowable = 0;
    double seconds = 0;
    std::string ToString() const;
  };

  // All allowable keys (rules + collision test), ascending. Parallel (TBB);
  // the result does not depend on the thread count. progress(done, total)
  // may be called from worker threads, one call at a time. Throws
  // std::runtime_error if there are more than 2^31 allowable poses (use
  // Count()).
  std::vector<std::uint64_t> EnumerateAllowable(
      Report* report = nullptr,
      const std::function<void(std::uint64_t, std::uint64_t)>& progress = {}) const;
  // The report alone, exact, without materialising the keys (pose_space.cc
  // explains the product structure used).
  Report Count() const;
  // Allowable keys of a coarser grid (every k-th value per angle, k chosen
  // per angle, greedily thinning the angle with the most remaining values)
  // with about `target` poses, ascending: the N* top-level exemplars
  // (method/exemplar.md §5 step 1). Returns all allowable keys if there are
  // at most `target`.
  std::vector<std::uint64_t> CoarseAllowable(std::uint64_t target) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mvpose::exemplar
