// Pose penalties E_p,pose of the local pose optimisation (method/mvpose.md
// (M8), the pose part of method/adapt.md (S9)/(S10)): a quadratic penalty on
// every bounded pose parameter that leaves its box [l_x, u_x], normalised by
// the box width,
//   E_p = sum_x ( max(x - u_x, l_x - x, 0) / (u_x - l_x) )^2.
// Units: radians (angles) and metres (root position); E_p is dimensionless.
#pragma once

#include <array>
#include <string>

#include <Eigen/Core>

#include "mvpose/sq/pose.h"

namespace mvpose::adapt {

// A box per full-body pose parameter (indexed by sq::pose_index). Entries
// with bounded[i] == false are not penalised.
struct PoseBounds {
  using Vector = Eigen::Matrix<double, sq::kFullBodyPoseDim, 1>;

  Vector lower = Vector::Zero();
  Vector upper = Vector::Zero();
  std::array<bool, sq::kFullBodyPoseDim> bounded{};

  // The ranges of the pose-space discretisation (method/exemplar.md §1,
  // Table A.1) in radians:
  //   torso  phi 75..90 deg, theta 80..100 deg, psi unbounded (full circle:
  //          the heading is free, and the angle may wrap);
  //   head   phi -30..0 deg, psi -30..30 deg; theta_h is held fixed by the
  //          optimiser (sq::kFixedHeadTheta) and not penalised;
  //   shoulders (both sides) phi -45..144, theta 15..148, psi -80..100 deg;
  //   elbows 0..140 deg.
  // The root position is unbounded (the person may stand anywhere), and so
  // are the hip and knee angles (Table A.1 covers the upper body only).
  static PoseBounds TableA1();

  // True if every bounded entry is finite with lower < upper; otherwise
  // false and *why names the entry.
  bool IsValid(std::string* why = nullptr) const;
};

// (M8) E_p of a full-body pose vector, and its gradient (S10) if `gradient`
// is not null: dE/dx = 2 (x - u_x) / (u_x - l_x)^2 above the box,
// 2 (x - l_x) / (u_x - l_x)^2 below it, 0 inside. Throws
// std::invalid_argument if the bounds are invalid.
double PosePenalty(const PoseBounds& bounds, const sq::FullBodyPose& pose,
                   Eigen::Matrix<double, sq::kFullBodyPoseDim, 1>* gradient = nullptr);
// The same on the 17 upper-body parameters (the leg entries of `bounds` are
// ignored).
double PosePenalty(const PoseBounds& bounds, const sq::UpperBodyPose& pose,
                   Eigen::Matrix<double, sq::kUpperBodyPoseDim, 1>* gradient = nullptr);

}  // namespace mvpose::adapt
