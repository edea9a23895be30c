#include "mvpose/tracking/inverse_kinematics.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>
#include <array>
#include <vector>

#include <ceres/tiny_solver.h>

#include "mvpose/sq/kinematics_t.h"

namespace mvpose::tracking {
namespace {

namespace pi = sq::pose_index;
using JacobianPose = Eigen::Matrix<double, 3, sq::kFullBodyPoseDim>;

// The part a location is rigidly attached to.
sq::Part PartOfLocation(sq::Location l) {
  switch (l) {
    case sq::Location::kTorsoCentre: return sq::Part::kTorso;
    case sq::Location::kHeadCentre: return sq::Part::kHead;
    case sq::Location::kLeftShoulder: return sq::Part::kLeftUpperArm;
    case sq::Location::kLeftElbow: return sq::Part::kLeftLowerArm;
    case sq::Location::kLeftWrist: return sq::Part::kLeftHand;
    case sq::Location::kRightShoulder: return sq::Part::kRightUpperArm;
    case sq::Location::kRightElbow: return sq::Part::kRightLowerArm;
    case sq::Location::kRightWrist: return sq::Part::kRightHand;
  }
  return sq::Part::kTorso;
}

// Residuals and closed-form Jacobian for ceres::TinySolver
// (docs/motion.md §5): weighted joint and location differences, part-axis
// differences and the prior on the free angles.
// kNumFree: 24 (full body) or 16 (upper body), theta_h excluded; a fixed
// size lets TinySolver work without allocating.
template <int kNumFree>
class IkProblem {
 public:
  using Scalar = double;
  enum { NUM_RESIDUALS = Eigen::Dynamic, NUM_PARAMETERS = kNumFree };

  IkProblem(const sq::BodyShape& shape, const IkTargets& targets, const sq::FullBodyPose& base,
            const sq::FullBodyPose& prior, const IkOptions& options)
      : shape_(shape), targets_(targets), base_(base), prior_(prior), prior_weight_(options.prior_weight) {
    for (int i = 0, k = 0; i <= kNumFree; ++i)
      if (i != pi::kHeadTheta) free_[k++] = i;
    num_residuals_ = 0;
    for (int j = 0; j < sq::kNumJoints; ++j)
      if (targets.joint_weights[j] > 0) num_residuals_ += 3;
    for (int l = 0; l < sq::kNumLocations; ++l)
      if (targets.location_weights[l] > 0) num_residuals_ += 3;
    for (int p = 0; p < sq::kNumFullBodyParts; ++p)
      if (targets.part_rotations[p] && targets.part_rotation_weights[p] > 0) num_residuals_ += 6;
    if (prior_weight_ > 0)
      for (int i : free_)
        if (i >= 3) ++num_residuals_;
  }

  int NumResiduals() const { return num_residuals_; }
  int NumParameters() const { return kNumFree; }

  sq::FullBodyPose PoseOf(const double* parameters) const {
    sq::FullBodyPose pose = base_;
    for (std::size_t k = 0; k < free_.size(); ++k) pose[free_[k]] = parameters[k];
    return pose;
  }

  bool operator()(const double* parameters, double* residuals, double* jacobian) const {
    const sq::FullBodyPose pose = PoseOf(parameters);
    const sq::PosedBody body = sq::PoseBody(shape_, pose);
    const int n = NumParameters();
    const int m = num_residuals_;
    int row = 0;
    JacobianPose J, J2;
    // jacobian is column-major m x n.
    auto put = [&](double w, const Eigen::Vector3d& r, const JacobianPose* Jr) {
      for (int a = 0; a < 3; ++a) residuals[row + a] = w * r[a];
      if (jacobian && Jr)
        for (int k = 0; k < n; ++k)
          for (int a = 0; a < 3; ++a) jacobian[k * m + row + a] = w * (*Jr)(a, free_[k]);
      row += 3;
    };
    for (int j = 0; j < sq::kNumJoints; ++j) {
      const double w = targets_.joint_weights[j];
      if (!(w > 0)) continue;
      const sq::Part part = sq::ChildPartOf(static_cast<sq::Joint>(j));
      if (jacobian) sq::PointJacobianWrtPose(body, part, body.joints[j], &J);
      put(w, body.joints[j] - targets_.joints[j], &J);
    }
    for (int l = 0; l < sq::kNumLocations; ++l) {
      const double w = targets_.location_weights[l];
      if (!(w > 0)) continue;
      const sq::Part part = PartOfLocation(static_cast<sq::Location>(l));
      if (jacobian) sq::PointJacobianWrtPose(body, part, body.locations[l], &J);
      put(w, body.locations[l] - targets_.locations[l], &J);
    }
    for (int p = 0; p < sq::kNumFullBodyParts; ++p) {
      const double w = targets_.part_rotation_weights[p];
      if (!targets_.part_rotations[p] || !(w > 0)) continue;
      const Eigen::Isometry3d& world_from_part = body.world_from_part[p];
      const Eigen::Vector3d o = world_from_part.translation();
      if (jacobian) sq::PointJacobianWrtPose(body, static_cast<sq::Part>(p), o, &J2);
      for (int axis : {0, 2}) {
        const Eigen::Vector3d a = world_from_part.linear().col(axis);
        // d(axis)/dq = J(o + a) - J(o): the translation columns cancel and
        // each rotational column becomes axis_d x a.
        if (jacobian) {
          sq::PointJacobianWrtPose(body, static_cast<sq::Part>(p), o + a, &J);
          J -= J2;
        }
        put(w, a - targets_.part_rotations[p]->col(axis), &J);
      }
    }
    if (prior_weight_ > 0) {
      for (int k = 0; k < n; ++k) {
        const int i = free_[k];
        if (i < 3) continue;
        residuals[row] = prior_weight_ * sq::WrapAngle(pose[i] - prior_[i]);
        if (jacobian) {
          for (int c = 0; c < n; ++c) jacobian[c * m + row] = 0;
          jacobian[k * m + row] = prior_weight_;
        }
        ++row;
      }
    }
    return true;
  }

 private:
  const sq::BodyShape& shape_;
  const IkTargets& targets_;
  sq::FullBodyPose base_, prior_;
  double prior_weight_;
  std::array<int, kNumFree> free_;
  int num_residuals_ = 0;
};

void CheckFinite(const Eigen::Vector3d& v, const char* what, int index) {
  if (!v.allFinite())
    throw std::invalid_argument(std::string("FitPose: ") + what + " target " + std::to_string(index) +
                                " is not finite");
}

template <int kNumFree>
void Solve(const sq::BodyShape& shape, const IkTargets& targets, const sq::FullBodyPose& base,
           const IkOptions& options, IkResult* result) {
  using Problem = IkProblem<kNumFree>;
  using Solver = ceres::TinySolver<Problem>;
  sq::FullBodyPose prior = options.prior_pose ? *options.prior_pose : base;
  typename Solver::Parameters x;
  for (int i = 0, k = 0; i <= kNumFree; ++i)
    if (i != pi::kHeadTheta) x[k++] = base[i];
  // Two rounds when the prior is the start: the second centres the prior on
  // the first solution, which removes most of the prior's pull on angles
  // the targets determine while keeping the ones they leave free.
  const int rounds = options.prior_pose || !(options.prior_weight > 0) ? 1 : 2;
  for (int round = 0; round < rounds; ++round) {
    Problem problem(shape, targets, base, prior, options);
    if (problem.NumResiduals() == 0) {
      result->pose = base;
      result->converged = true;
      break;
    }
    Solver solver;
    solver.options.max_num_iterations = options.max_iterations;
    solver.options.function_tolerance = options.function_tolerance;
    solver.options.parameter_tolerance = options.parameter_tolerance;
    solver.options.gradient_tolerance = options.gradient_tolerance;
    solver.options.cost_threshold = 0;
    const auto summary = solver.Solve(problem, &x);
    result->pose = problem.PoseOf(x.data());
    result->final_cost = summary.final_cost;
    result->iterations += summary.iterations;
    result->converged = summary.status == Solver::GRADIENT_TOO_SMALL ||
                        summary.status == Solver::RELATIVE_STEP_SIZE_TOO_SMALL ||
                        summary.status == Solver::COST_TOO_SMALL ||
                        summary.status == Solver::COST_CHANGE_TOO_SMALL;
    prior = result->pose;
  }
  result->pose.Canonicalize();
}

}  // namespace

IkTargets::IkTargets() {
  for (auto& j : joints) j.setZero();
  for (auto& l : locations) l.setZero();
  joint_weights.fill(1.0);
  location_weights.fill(0.0);
  part_rotation_weights.fill(0.05);
}

IkTargets IkTargets::FromJoints(const std::array<Eigen::Vector3d, sq::kNumJoints>& joints) {
  IkTargets t;
  t.joints = joints;
  return t;
}

bool IkOptions::IsValid(std::string* why) const {
  auto fail = [why](const char* m) {
    if (why) *why = m;
    return false;
  };
  if (!(prior_weight >= 0) || !std::isfinite(prior_weight)) return fail("prior_weight must be finite and >= 0");
  if (max_iterations < 1) return fail("max_iterations must be >= 1");
  if (!(function_tolerance >= 0) || !(parameter_tolerance >= 0) || !(gradient_tolerance >= 0))
    return fail("tolerances must be >= 0");
  if (prior_pose && !prior_pose->IsFinite()) return fail("prior_pose must be finite");
  return true;
}

IkResult FitPose(const sq::BodyShape& shape, const IkTargets& targets, const sq::FullBodyPose& initial,
                 const IkOptions& options) {
  std::string why;
  if (!shape.IsValid(&why)) throw std::invalid_argument("FitPose: invalid shape: " + why);
  if (!options.IsValid(&why)) throw std::invalid_argument("FitPose: invalid options: " + why);
  if (!initial.IsFinite()) throw std::invalid_argument("FitPose: the initial pose is not finite");
  for (int j = 0; j < sq::kNumJoints; ++j)
    if (targets.joint_weights[j] > 0) CheckFinite(targets.joints[j], "joint", j);
  for (int l = 0; l < sq::kNumLocations; ++l)
    if (targets.location_weights[l] > 0) CheckFinite(targets.locations[l], "location", l);
  for (int p = 0; p < sq::kNumFullBodyParts; ++p)
    if (targets.part_rotations[p] && targets.part_rotation_weights[p] > 0 &&
        !targets.part_rotations[p]->allFinite())
      throw std::invalid_argument("FitPose: part rotation target " + std::to_string(p) + " is not finite");

  sq::FullBodyPose base = initial;
  base[pi::kHeadTheta] = sq::kFixedHeadTheta;
  IkResult result;
  if (options.upper_body_only) {
    Solve<sq::kUpperBodyPoseDim - 1>(shape, targets, base, options, &result);
  } else {
    Solve<sq::kFullBodyPoseDim - 1>(shape, targets, base, options, &result);
  }
  const sq::PosedBody body = sq::PoseBody(shape, result.pose);
  double sum = 0, weight = 0;
  for (int j = 0; j < sq::kNumJoints; ++j) {
    if (!(targets.joint_weights[j] > 0)) continue;
    sum += (body.joints[j] - targets.joints[j]).squaredNorm();
    weight += 1;
  }
  result.joint_rms = weight > 0 ? std::sqrt(sum / weight) : 0;
  sum = weight = 0;
  for (int l = 0; l < sq::kNumLocations; ++l) {
    if (!(targets.location_weights[l] > 0)) continue;
    sum += (body.locations[l] - targets.locations[l]).squaredNorm();
    weight += 1;
  }
  result.location_rms = weight > 0 ? std::sqrt(sum / weight) : 0;
  return result;
}

IkResult FitPose(const sq::BodyShape& shape, const std::array<Eigen::Vector3d, sq::kNumJoints>& joints,
                 const sq::FullBodyPose& initial, const IkOptions& options) {
  return FitPose(shape, IkTargets::FromJoints(joints), initial, options);
}

}  // namespace mvpose::tracking

namespace mvpose::tracking {
namespace {

// R = Rz(phi) Ry(theta) Rz(psi) with theta in [0, pi]; at theta = 0 or pi
// the split between phi and psi is arbitrary (phi = 0).
Eigen::Vector3d DecomposeZyz(const Eigen::Matrix3d& r) {
  const double theta = std::acos(std::clamp(r(2, 2), -1.0, 1.0));
  const double s = std::hypot(r(0, 2), r(1, 2));
  if (s < 1e-9) {
    // theta = 0: R = Rz(phi + psi); theta = pi: R = Rz(phi - psi) Ry(pi).
    if (r(2, 2) > 0) return {0.0, theta, std::atan2(r(1, 0), r(0, 0))};
    return {0.0, theta, std::atan2(r(1, 0), -r(0, 0))};
  }
  return {std::atan2(r(1, 2), r(0, 2)), theta, std::atan2(r(2, 1), -r(2, 0))};
}

// Signed angle from z_upper to z_lower about the upper part's x axis.
double HingeAngle(const Eigen::Matrix3d& upper, const Eigen::Matrix3d& lower) {
  const Eigen::Vector3d zu = upper.col(2), zl = lower.col(2);
  return std::atan2(upper.col(0).dot(zu.cross(zl)), zu.dot(zl));
}

}  // namespace

sq::FullBodyPose PoseFromPartFrames(
    const std::array<Eigen::Isometry3d, sq::kNumFullBodyParts>& world_from_part) {
  namespace bf = sq::body_frames;
  auto R = [&](sq::Part p) -> Eigen::Matrix3d { return world_from_part[static_cast<int>(p)].linear(); };
  const Eigen::Matrix3d A = bf::WorldFromPose(), B = bf::LimbBase(), M = bf::Mirror(), H = bf::HeadBase();
  sq::FullBodyPose pose;
  pose.set_position(world_from_part[0].translation());
  const Eigen::Matrix3d Rt = R(sq::Part::kTorso);
  pose.vector().segment<3>(pi::kTorsoPhi) = DecomposeZyz(A.transpose() * Rt);
  const Eigen::Vector3d head = DecomposeZyz(H.transpose() * Rt.transpose() * R(sq::Part::kHead));
  pose[pi::kHeadPhi] = head[0];
  pose[pi::kHeadTheta] = sq::kFixedHeadTheta;
  pose[pi::kHeadPsi] = head[2];
  struct Limb {
    sq::Part upper, lower;
    int dof;
    bool right;
    double bend_sign;  // lower = upper * Rx(bend_sign * angle)
  };
  const Limb limbs[] = {
      {sq::Part::kLeftUpperArm, sq::Part::kLeftLowerArm, pi::kLeftShoulderPhi, false, -1},
      {sq::Part::kRightUpperArm, sq::Part::kRightLowerArm, pi::kRightShoulderPhi, true, -1},
      {sq::Part::kLeftUpperLeg, sq::Part::kLeftLowerLeg, pi::kLeftHipPhi, false, 1},
      {sq::Part::kRightUpperLeg, sq::Part::kRightLowerLeg, pi::kRightHipPhi, true, 1},
  };
  for (const Limb& l : limbs) {
    const Eigen::Matrix3d torso_from_upper = Rt.transpose() * R(l.upper);
    const Eigen::Matrix3d e = l.right ? Eigen::Matrix3d(B * M * torso_from_upper * M)
                                      : Eigen::Matrix3d(B * torso_from_upper);
    pose.vector().segment<3>(l.dof) = DecomposeZyz(e);
    pose[l.dof + 3] = l.bend_sign * HingeAngle(R(l.upper), R(l.lower));
  }
  pose.Canonicalize();
  return pose;
}

}  // namespace mvpose::tracking

namespace mvpose::tracking {

namespace {

sq::FullBodyPose Twin(const sq::BodyShape& shape, const sq::FullBodyPose& full, bool legs, double* joint_rms) {
  if (!full.IsFinite()) throw std::invalid_argument("TurnedTwin: the pose is not finite");
  const sq::PosedBody body = sq::PoseBody(shape, full);
  IkTargets targets;
  targets.joint_weights.fill(0.0);
  using J = sq::Joint;
  auto target = [&](J joint, J from) {
    targets.joints[static_cast<int>(joint)] = body.JointOf(from);
    targets.joint_weights[static_cast<int>(joint)] = 1.0;
  };
  target(J::kNeckBase, J::kNeckBase);
  target(J::kHead, J::kHead);
  std::vector<std::pair<J, J>> pairs = {
      {J::kLeftShoulder, J::kRightShoulder}, {J::kLeftElbow, J::kRightElbow}, {J::kLeftWrist, J::kRightWrist}};
  if (legs) {
    pairs.insert(pairs.end(),
                 {{J::kLeftHip, J::kRightHip}, {J::kLeftKnee, J::kRightKnee}, {J::kLeftAnkle, J::kRightAnkle}});
  }
  for (auto [left, right] : pairs) {
    target(left, right);
    target(right, left);
  }
  // The torso and head turned about the torso's long axis (its part z axis):
  // the torso keeps the space it fills, leaning the same way.
  const Eigen::Vector3d axis = body.WorldFromPart(sq::Part::kTorso).linear().col(2);
  const Eigen::Matrix3d turn = Eigen::AngleAxisd(M_PI, axis).toRotationMatrix();
  for (sq::Part part : {sq::Part::kTorso, sq::Part::kHead}) {
    const int p = static_cast<int>(part);
    targets.part_rotations[p] = turn * body.WorldFromPart(part).linear();
    targets.part_rotation_weights[p] = 1.0;
  }
  IkOptions options;
  options.upper_body_only = !legs;
  // Starting points: psi_t turned, the limb angles exchanged or kept.
  sq::FullBodyPose exchanged = full;
  exchanged[pi::kTorsoPsi] += M_PI;
  sq::FullBodyPose kept = exchanged;
  for (int k = 0; k < 4; ++k) {
    std::swap(exchanged[pi::kLeftShoulderPhi + k], exchanged[pi::kRightShoulderPhi + k]);
    if (legs) std::swap(exchanged[pi::kLeftHipPhi + k], exchanged[pi::kRightHipPhi + k]);
  }
  IkResult best;
  bool have = false;
  for (const sq::FullBodyPose& start : {exchanged, kept}) {
    options.prior_pose = start;
    IkResult r = FitPose(shape, targets, start, options);
    if (!have || r.final_cost < best.final_cost) {
      best = r;
      have = true;
    }
  }
  if (joint_rms) *joint_rms = best.joint_rms;
  best.pose.Canonicalize();
  return best.pose;
}

}  // namespace

sq::UpperBodyPose TurnedTwin(const sq::BodyShape& shape, const sq::UpperBodyPose& pose, double* joint_rms) {
  if (!pose.IsFinite()) throw std::invalid_argument("TurnedTwin: the pose is not finite");
  sq::UpperBodyPose twin = Twin(shape, pose.ToFullBody(), /*legs=*/false, joint_rms).UpperBody();
  twin.Canonicalize();
  return twin;
}

sq::FullBodyPose TurnedTwin(const sq::BodyShape& shape, const sq::FullBodyPose& pose, double* joint_rms) {
  return Twin(shape, pose, /*legs=*/true, joint_rms);
}

}  // namespace mvpose::tracking
