// Inverse kinematics: the model pose (sq::FullBodyPose, theta_h fixed)
// whose joints, locations and part orientations best match given 3D
// targets, by Levenberg-Marquardt (Ceres) with the closed-form Jacobians of
// sq/kinematics.h. Used to fit the model to retargeted motion capture and,
// in the tracker, to turn predicted joint positions into a pose.
// docs/motion.md §5.
#pragma once

#include <array>
#include <optional>
#include <string>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "mvpose/sq/body.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/pose.h"

namespace mvpose::tracking {

struct IkTargets {
  // Joint targets (world, metres) with per-joint weights (0 = unused).
  std::array<Eigen::Vector3d, sq::kNumJoints> joints;
  std::array<double, sq::kNumJoints> joint_weights;
  // Location targets (sq::Location); weight 0 = unused (the default).
  std::array<Eigen::Vector3d, sq::kNumLocations> locations;
  std::array<double, sq::kNumLocations> location_weights;
  // Target rotation (world_from_part) per part; fitted through the x and z
  // axes of the part, residual = weight * (axis_model - axis_target)
  // (metres per unit of axis difference). Unset = unused.
  std::array<std::optional<Eigen::Matrix3d>, sq::kNumFullBodyParts> part_rotations;
  std::array<double, sq::kNumFullBodyParts> part_rotation_weights;

  IkTargets();  // no targets, all weights 1 (joints, locations), 0.05 (rotations)
  // Every joint with weight 1.
  static IkTargets FromJoints(const std::array<Eigen::Vector3d, sq::kNumJoints>& joints);
};

struct IkOptions {
  // Weak prior toward the prior pose (the initial one by default) on the
  // angles: residual = prior_weight * (angle - prior angle), metres per
  // radian. Resolves twists the targets leave free (a straight elbow).
  double prior_weight = 1e-3;
  std::optional<sq::FullBodyPose> prior_pose;
  // Fit the 17 upper-body dimensions only (the legs keep the initial angles).
  bool upper_body_only = false;
  int max_iterations = 100;
  double function_tolerance = 1e-13;  // absolute change of the cost (m^2)
  double parameter_tolerance = 1e-9;   // relative step size
  double gradient_tolerance = 1e-12;

  bool IsValid(std::string* why = nullptr) const;
};

struct IkResult {
  sq::FullBodyPose pose;       // canonicalised (sq::FullBodyPose::Canonicalize)
  double joint_rms = 0;        // RMS distance (m) of the weighted-in joints to their targets
  double location_rms = 0;     // same for the locations used (0 if none)
  double final_cost = 0;       // Ceres cost (1/2 sum of squared residuals)
  int iterations = 0;
  bool converged = false;
};

// Fits the pose from `initial` (warm start). theta_h stays kFixedHeadTheta.
// std::invalid_argument for an invalid shape or options, or a non-finite
// initial pose or target.
IkResult FitPose(const sq::BodyShape& shape, const IkTargets& targets, const sq::FullBodyPose& initial,
                 const IkOptions& options = {});
// Joints only, all weighted 1.
IkResult FitPose(const sq::BodyShape& shape, const std::array<Eigen::Vector3d, sq::kNumJoints>& joints,
                 const sq::FullBodyPose& initial, const IkOptions& options = {});

// A pose read off part frames by Euler decomposition (a starting point for
// FitPose): root = torso origin; torso, head and shoulder/hip angles from
// the rotations of the torso, head and upper parts; elbows and knees from
// the angle between the upper and lower parts' z axes about the upper
// part's x axis. Exact (up to the Euler chart) for frames made by
// sq::PoseBody; theta_h is set to kFixedHeadTheta. Canonicalised.
sq::FullBodyPose PoseFromPartFrames(
    const std::array<Eigen::Isometry3d, sq::kNumFullBodyParts>& world_from_part);

// The front/back-turned twin of an upper-body pose: the torso and head
// turned by 180 degrees about the torso's long axis (the vertical for an
// upright torso; the torso keeps the space it fills), and each arm put where
// the other one was (the left elbow and wrist at the right ones' positions
// and vice versa). A pose and its twin have nearly the same silhouettes
// from every side; they differ in which parts occlude which, in the
// direction the elbows bend and in the texture. Fitted by FitPose (upper
// body) to the exchanged joints and the turned torso and head rotations,
// from two starting points (psi_t turned, the arm angles exchanged or kept); the
// better fit is returned. *joint_rms (if given) is its RMS joint distance
// (m) to the exchanged joints: a few millimetres when the twin exists
// within the model's joints, more when an arm cannot reach. Throws
// std::invalid_argument for an invalid shape or a non-finite pose.
sq::UpperBodyPose TurnedTwin(const sq::BodyShape& shape, const sq::UpperBodyPose& pose,
                             double* joint_rms = nullptr);
// The same for a full-body pose: the legs are exchanged as well (hips,
// knees and ankles), and *joint_rms is over all 14 joints.
sq::FullBodyPose TurnedTwin(const sq::BodyShape& shape, const sq::FullBodyPose& pose,
                            double* joint_rms = nullptr);

}  // namespace mvpose::tracking
