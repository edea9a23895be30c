// The anthropometric shape penalty of the shape adaptation (method/adapt.md
// (S9), (S10)):
//   E_p,shape = sum_x ( max(x - u_x, l_x - x, 0) / (u_x - l_x) )^2
//             + sum_g ( max(0, d_M,g - 3) )^2,
//   d_M,g = sqrt((y_g - mu_g)^T Sigma_g^-1 (y_g - mu_g)),
// x running over the 63 shape parameters (a box each) and g over four
// Gaussians of body dimensions y derived from the shape: the (upper, lower)
// arm lengths, the (thigh, shank) leg lengths, the head extents (breadth,
// length, height) and the torso extents (breadth, depth, height)
// (method/adapt.md E.9: the printed Q lists only arms and legs, the text
// adds head and torso; all four are used).
//
// Statistics: public ANSUR II (2012) male summary statistics (see
// ShapePrior::AnsurIIMale() in anthropometry.cc for every number and its
// source); the means equal the dimensions of sq::BodyShape::Generic(), so
// the generic model has d_M = 0.
//
// Also the model vertex error over all 15 parts (ShapeVertexError), the
// full-body companion of sq::ModelVertexError (which covers the 9
// upper-body parts, (Q11)).
//
// Units: metres; the penalty is dimensionless.
#pragma once

#include <array>
#include <string>
#include <string_view>

#include <Eigen/Core>

#include "mvpose/sq/body.h"

namespace mvpose::adapt {

// The derived body dimensions y (metres), in this order.
namespace anthropometric_index {
inline constexpr int kUpperArmLength = 0;  // acromion-radiale: 2 a3_u.arm + r_ua
inline constexpr int kLowerArmLength = 1;  // radiale-stylion: 2 a3_l.arm
inline constexpr int kThighLength = 2;     // hip to knee joint: 2 a3_u.leg
inline constexpr int kShankLength = 3;     // knee to ankle joint: 2 a3_l.leg
inline constexpr int kHeadBreadth = 4;     // 2 a1_head
inline constexpr int kHeadLength = 5;      // 2 a2_head
inline constexpr int kHeadHeight = 6;      // 2 a3_head
inline constexpr int kTorsoBreadth = 7;    // 2 a1_torso (waist breadth)
inline constexpr int kTorsoDepth = 8;      // 2 a2_torso (chest depth)
inline constexpr int kTorsoHeight = 9;     // 2 a3_torso (suprasternale - trochanterion)
}  // namespace anthropometric_index
inline constexpr int kNumAnthropometricDims = 10;

// The four Gaussians of (S9), as contiguous blocks of y.
struct AnthropometricGroup {
  std::string_view name;  // "arm", "leg", "head", "torso"
  int begin = 0;
  int size = 0;
};
inline constexpr std::array<AnthropometricGroup, 4> kAnthropometricGroups{{
    {"arm", 0, 2},
    {"leg", 2, 2},
    {"head", 4, 3},
    {"torso", 7, 3},
}};

using AnthropometricVector = Eigen::Matrix<double, kNumAnthropometricDims, 1>;
using AnthropometricJacobian =
    Eigen::Matrix<double, kNumAnthropometricDims, sq::BodyShape::kNumParams>;

// y(q_shape) and, if J is not null, dy/dq_shape. r_ua = max(a1, a2) of the
// upper arm as in the joint offsets (at a tie the derivative goes to a1,
// as in sq::JointOffset).
AnthropometricVector AnthropometricDimensions(const sq::BodyShape& shape,
                                              AnthropometricJacobian* J = nullptr);

// A box per shape parameter (order of sq::BodyShape::AsVector()).
struct ShapeBounds {
  using Vector = sq::BodyShape::Vector;
  Vector lower = Vector::Zero();
  Vector upper = Vector::Zero();

  // Adult ranges (see anthropometry.cc): half-extents per part type well
  // beyond +-4 SD of the ANSUR II dimensions they model; squareness
  // e1, e2 in [0.1, 1] (the method's (0, 1], with a lower end that keeps
  // the surface away from the degenerate e -> 0); tapering in [-0.6, 0.6].
  static ShapeBounds Default();

  // Every entry finite with lower < upper; otherwise false and *why names
  // the parameter.
  bool IsValid(std::string* why = nullptr) const;
};

// The name of body dimension i (0 .. kNumAnthropometricDims - 1), e.g.
// "upper arm length"; "?" outside.
std::string_view AnthropometricDimensionName(int index);

// The name of shape parameter i, e.g. "upper_arm.a3".
std::string ShapeParameterName(int index);

struct ShapePrior {
  ShapeBounds bounds = ShapeBounds::Default();
  AnthropometricVector mean = AnthropometricVector::Zero();
  // Block diagonal over kAnthropometricGroups (entries outside the blocks
  // are ignored); each block symmetric positive definite.
  Eigen::Matrix<double, kNumAnthropometricDims, kNumAnthropometricDims> covariance =
      Eigen::Matrix<double, kNumAnthropometricDims, kNumAnthropometricDims>::Identity();
  // The Mahalanobis distance below which a Gaussian costs nothing (S9).
  double threshold = 3.0;

  // ANSUR II (2012) men (see anthropometry.cc for the numbers).
  static ShapePrior AnsurIIMale();

  bool IsValid(std::string* why = nullptr) const;
};

// The terms of E_p,shape, for reports and tests.
struct ShapePenaltyTerms {
  double box = 0;                                                  // the sum over the 63 boxes
  double gaussian = 0;                                             // the sum over the 4 groups
  std::array<double, kAnthropometricGroups.size()> mahalanobis{};  // d_M per group
  double total() const { return box + gaussian; }
};

// (S9) E_p,shape and, if gradient is not null, (S10) its gradient with
// respect to q_shape. Throws std::invalid_argument for an invalid prior or
// a non-finite shape vector (the shape itself need not be a valid
// superquadric body: the penalty is what pulls it back).
double ShapePenalty(const ShapePrior& prior, const sq::BodyShape::Vector& shape,
                    sq::BodyShape::Vector* gradient = nullptr, ShapePenaltyTerms* terms = nullptr);
double ShapePenalty(const ShapePrior& prior, const sq::BodyShape& shape,
                    sq::BodyShape::Vector* gradient = nullptr, ShapePenaltyTerms* terms = nullptr);

// Mean distance (metres) between corresponding vertices of the 15 parts of
// two shapes, both in sq::FullBodyPose::Canonical() (T-pose, legs straight,
// torso centre at the origin), vertices corresponding by index on the
// linear grid of sq::ModelVertexError (kModelVertexGridU x
// kModelVertexGridV). sq::ModelVertexError is the same over the 9
// upper-body parts. Throws std::invalid_argument for an invalid shape.
double ShapeVertexError(const sq::BodyShape& a, const sq::BodyShape& b);

}  // namespace mvpose::adapt
