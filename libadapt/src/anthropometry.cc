#include "mvpose/adapt/anthropometry.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <Eigen/Cholesky>

#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/metrics.h"
#include "mvpose/sq/pose.h"
#include "mvpose/sq/superquadric.h"

namespace mvpose::adapt {
namespace {

namespace ai = anthropometric_index;
constexpr int kP = sq::SuperquadricParams::kNumParams;  // 7
constexpr int kA1 = 0, kA2 = 1, kA3 = 2, kE1 = 3, kE2 = 4, kTx = 5, kTy = 6;

constexpr int Index(sq::PartType type, int param) { return kP * static_cast<int>(type) + param; }

}  // namespace

AnthropometricVector AnthropometricDimensions(const sq::BodyShape& shape,
                                              AnthropometricJacobian* J) {
  using sq::PartType;
  const sq::SuperquadricParams& ua = shape[PartType::kUpperArm];
  const sq::SuperquadricParams& la = shape[PartType::kLowerArm];
  const sq::SuperquadricParams& ul = shape[PartType::kUpperLeg];
  const sq::SuperquadricParams& ll = shape[PartType::kLowerLeg];
  const sq::SuperquadricParams& head = shape[PartType::kHead];
  const sq::SuperquadricParams& torso = shape[PartType::kTorso];
  // The acromion lies r_ua above the shoulder joint (docs/body-model.md §5),
  // as in sq::JointOffset: at a tie the a1 branch.
  const bool r_is_a1 = ua.a1 >= ua.a2;
  const double r_ua = r_is_a1 ? ua.a1 : ua.a2;
  AnthropometricVector y;
  y[ai::kUpperArmLength] = 2 * ua.a3 + r_ua;
  y[ai::kLowerArmLength] = 2 * la.a3;
  y[ai::kThighLength] = 2 * ul.a3;
  y[ai::kShankLength] = 2 * ll.a3;
  y[ai::kHeadBreadth] = 2 * head.a1;
  y[ai::kHeadLength] = 2 * head.a2;
  y[ai::kHeadHeight] = 2 * head.a3;
  y[ai::kTorsoBreadth] = 2 * torso.a1;
  y[ai::kTorsoDepth] = 2 * torso.a2;
  y[ai::kTorsoHeight] = 2 * torso.a3;
  if (J != nullptr) {
    J->setZero();
    (*J)(ai::kUpperArmLength, Index(PartType::kUpperArm, kA3)) = 2;
    (*J)(ai::kUpperArmLength, Index(PartType::kUpperArm, r_is_a1 ? kA1 : kA2)) = 1;
    (*J)(ai::kLowerArmLength, Index(PartType::kLowerArm, kA3)) = 2;
    (*J)(ai::kThighLength, Index(PartType::kUpperLeg, kA3)) = 2;
    (*J)(ai::kShankLength, Index(PartType::kLowerLeg, kA3)) = 2;
    (*J)(ai::kHeadBreadth, Index(PartType::kHead, kA1)) = 2;
    (*J)(ai::kHeadLength, Index(PartType::kHead, kA2)) = 2;
    (*J)(ai::kHeadHeight, Index(PartType::kHead, kA3)) = 2;
    (*J)(ai::kTorsoBreadth, Index(PartType::kTorso, kA1)) = 2;
    (*J)(ai::kTorsoDepth, Index(PartType::kTorso, kA2)) = 2;
    (*J)(ai::kTorsoHeight, Index(PartType::kTorso, kA3)) = 2;
  }
  return y;
}

// ---------------------------------------------------------------------------
// Bounds

ShapeBounds ShapeBounds::Default() {
  using sq::PartType;
  ShapeBounds b;
  // Half-extents in metres, (lower, upper) for a1, a2, a3 of each part type.
  // Chosen to contain adult bodies generously (the Gaussians below do the
  // fine work): each range spans the ANSUR II dimension it models (mean
  // +- 4 SD, see AnsurIIMale()) plus the variation of clothing; for the
  // girth-derived radii (limbs, neck) the generic radius x (0.6, 1.6).
  struct Range {
    double lo, hi;
  };
  auto set_a = [&b](PartType type, Range a1, Range a2, Range a3) {
    b.lower[Index(type, kA1)] = a1.lo;
    b.upper[Index(type, kA1)] = a1.hi;
    b.lower[Index(type, kA2)] = a2.lo;
    b.upper[Index(type, kA2)] = a2.hi;
    b.lower[Index(type, kA3)] = a3.lo;
    b.upper[Index(type, kA3)] = a3.hi;
  };
  set_a(PartType::kTorso, {0.10, 0.25}, {0.08, 0.18}, {0.18, 0.35});
  set_a(PartType::kNeck, {0.035, 0.09}, {0.035, 0.09}, {0.015, 0.08});
  set_a(PartType::kHead, {0.06, 0.10}, {0.08, 0.125}, {0.09, 0.14});
  set_a(PartType::kUpperArm, {0.028, 0.08}, {0.028, 0.08}, {0.11, 0.19});
  set_a(PartType::kLowerArm, {0.022, 0.06}, {0.022, 0.06}, {0.10, 0.17});
  set_a(PartType::kHand, {0.03, 0.06}, {0.008, 0.03}, {0.07, 0.12});
  set_a(PartType::kUpperLeg, {0.05, 0.13}, {0.05, 0.13}, {0.16, 0.28});
  set_a(PartType::kLowerLeg, {0.03, 0.08}, {0.03, 0.08}, {0.16, 0.26});
  set_a(PartType::kFoot, {0.035, 0.07}, {0.02, 0.05}, {0.11, 0.16});
  for (int t = 0; t < sq::kNumPartTypes; ++t) {
    const PartType type = static_cast<PartType>(t);
    // method/superquadric.md: e1, e2 in (0, 1]; |t| <= 1 is the
    // superquadric's own limit, 0.6 keeps the ends from collapsing.
    for (int k : {kE1, kE2}) {
      b.lower[Index(type, k)] = 0.1;
      b.upper[Index(type, k)] = 1.0;
    }
    for (int k : {kTx, kTy}) {
      b.lower[Index(type, k)] = -0.6;
      b.upper[Index(type, k)] = 0.6;
    }
  }
  return b;
}

bool ShapeBounds::IsValid(std::string* why) const {
  for (int i = 0; i < sq::BodyShape::kNumParams; ++i) {
    if (!std::isfinite(lower[i]) || !std::isfinite(upper[i]) || !(lower[i] < upper[i])) {
      if (why != nullptr) {
        *why = "bound of " + ShapeParameterName(i) + ": expected finite lower < upper, got [" +
               std::to_string(lower[i]) + ", " + std::to_string(upper[i]) + "]";
      }
      return false;
    }
  }
  return true;
}

std::string_view AnthropometricDimensionName(int index) {
  static constexpr std::array<std::string_view, kNumAnthropometricDims> kNames = {
      "upper arm length", "lower arm length", "thigh length", "shank length", "head breadth",
      "head length",      "head height",      "torso breadth", "torso depth", "torso height"};
  if (index < 0 || index >= kNumAnthropometricDims) return "?";
  return kNames[index];
}

std::string ShapeParameterName(int index) {
  static constexpr const char* kParamNames[kP] = {"a1", "a2", "a3", "e1", "e2", "tx", "ty"};
  if (index < 0 || index >= sq::BodyShape::kNumParams) {
    throw std::invalid_argument("ShapeParameterName: index " + std::to_string(index) +
                                " outside [0, 63)");
  }
  return std::string(sq::Name(static_cast<sq::PartType>(index / kP))) + "." +
         kParamNames[index % kP];
}

// ---------------------------------------------------------------------------
// Prior

ShapePrior ShapePrior::AnsurIIMale() {
  // Source: C. C. Gordon et al., "2012 Anthropometric Survey of U.S. Army
  // Personnel: Methods and Summary Statistics", NATICK/TR-15/007 (2014),
  // summary statistics of the men (n = 4,082; public working database).
  // Means: the values sq::BodyShape::Generic() is built from
  // (docs/body-model.md §5), so the generic model sits at the mean. Standard
  // deviations (mm), rounded:
  //   acromion-radiale length          335.2  SD 17.1
  //   radiale-stylion length           267.9  SD 14.3
  //   trochanterion height             918    SD 46.7
  //   knee height, midpatella          488.4  SD 26.3
  //   lateral malleolus height          72    SD  5.5
  //   suprasternale height            1442    SD 62.3
  //   head breadth                     155.9  SD  5.6
  //   head length                      199.5  SD  7.1
  //   waist breadth                    320    SD 28
  //   chest depth                      254    SD 20
  //   head height (menton-vertex)      232    SD 11   (not an ANSUR II
  //       dimension; the SD is an estimate, ~5 % like the other head
  //       dimensions' 3.5-5 %)
  // The segment lengths of the model are differences of heights, whose SDs
  // follow from the height SDs and their correlation r (assumed, typical of
  // the ANSUR correlation tables for neighbouring heights):
  //   thigh = trochanterion - knee height, r = 0.85:   SD 28
  //   shank = knee height - lateral malleolus, r = 0.5: SD 24
  //   torso = suprasternale - trochanterion, r = 0.85: SD 33
  // Correlations between the dimensions of one group (assumed, order of
  // magnitude of published segment-length correlations; they only tilt the
  // 3-sigma ellipsoids): upper/lower arm 0.75; thigh/shank 0.7; head
  // breadth/length 0.3, breadth/height 0.2, length/height 0.3; torso
  // breadth/depth 0.75 (both follow body mass), breadth/height 0.3,
  // depth/height 0.2.
  // The numbers marked as rounded in docs/body-model.md should be checked
  // against the report's tables before they are relied on to the millimetre;
  // at the 3-SD threshold such differences are immaterial.
  ShapePrior prior;
  prior.mean = AnthropometricDimensions(sq::BodyShape::Generic());
  AnthropometricVector sd;
  sd[ai::kUpperArmLength] = 0.0171;
  sd[ai::kLowerArmLength] = 0.0143;
  sd[ai::kThighLength] = 0.028;
  sd[ai::kShankLength] = 0.024;
  sd[ai::kHeadBreadth] = 0.0056;
  sd[ai::kHeadLength] = 0.0071;
  sd[ai::kHeadHeight] = 0.011;
  sd[ai::kTorsoBreadth] = 0.028;
  sd[ai::kTorsoDepth] = 0.020;
  sd[ai::kTorsoHeight] = 0.033;
  Eigen::Matrix<double, kNumAnthropometricDims, kNumAnthropometricDims> r =
      Eigen::Matrix<double, kNumAnthropometricDims, kNumAnthropometricDims>::Identity();
  auto corr = [&r](int i, int j, double value) { r(i, j) = r(j, i) = value; };
  corr(ai::kUpperArmLength, ai::kLowerArmLength, 0.75);
  corr(ai::kThighLength, ai::kShankLength, 0.7);
  corr(ai::kHeadBreadth, ai::kHeadLength, 0.3);
  corr(ai::kHeadBreadth, ai::kHeadHeight, 0.2);
  corr(ai::kHeadLength, ai::kHeadHeight, 0.3);
  corr(ai::kTorsoBreadth, ai::kTorsoDepth, 0.75);
  corr(ai::kTorsoBreadth, ai::kTorsoHeight, 0.3);
  corr(ai::kTorsoDepth, ai::kTorsoHeight, 0.2);
  prior.covariance = sd.asDiagonal() * r * sd.asDiagonal();
  return prior;
}

bool ShapePrior::IsValid(std::string* why) const {
  auto fail = [why](const std::string& msg) {
    if (why != nullptr) *why = msg;
    return false;
  };
  std::string sub;
  if (!bounds.IsValid(&sub)) return fail("bounds: " + sub);
  if (!mean.allFinite()) return fail("mean is not finite");
  if (!(std::isfinite(threshold) && threshold >= 0))
    return fail("threshold must be finite and >= 0");
  for (const AnthropometricGroup& g : kAnthropometricGroups) {
    const Eigen::MatrixXd block = covariance.block(g.begin, g.begin, g.size, g.size);
    if (!block.allFinite() || !block.isApprox(block.transpose(), 1e-12)) {
      return fail("covariance of group " + std::string(g.name) + " is not finite and symmetric");
    }
    Eigen::LLT<Eigen::MatrixXd> llt(block);
    if (llt.info() != Eigen::Success) {
      return fail("covariance of group " + std::string(g.name) + " is not positive definite");
    }
  }
  return true;
}

double ShapePenalty(const ShapePrior& prior, const sq::BodyShape::Vector& q,
                    sq::BodyShape::Vector* gradient, ShapePenaltyTerms* terms) {
  std::string why;
  if (!prior.IsValid(&why)) throw std::invalid_argument("ShapePenalty: prior: " + why);
  if (!q.allFinite()) throw std::invalid_argument("ShapePenalty: shape vector is not finite");
  if (gradient != nullptr) gradient->setZero();
  ShapePenaltyTerms t;
  // Boxes: method/adapt.md (S9), gradient (S10).
  for (int i = 0; i < sq::BodyShape::kNumParams; ++i) {
    const double l = prior.bounds.lower[i];
    const double u = prior.bounds.upper[i];
    const double width = u - l;
    double excess = 0;  // signed: negative below the box
    if (q[i] > u) excess = q[i] - u;
    if (q[i] < l) excess = q[i] - l;
    t.box += (excess / width) * (excess / width);
    if (gradient != nullptr) (*gradient)[i] += 2 * excess / (width * width);
  }
  // Gaussians. AnthropometricDimensions reads only a1..a3 (linear in q), so
  // it may be evaluated on a shape that is not a valid body.
  sq::BodyShape shape;
  for (int p = 0; p < sq::kNumPartTypes; ++p) {
    const auto s = q.segment<kP>(kP * p);
    shape.parts[p].a1 = s[kA1];
    shape.parts[p].a2 = s[kA2];
    shape.parts[p].a3 = s[kA3];
  }
  AnthropometricJacobian J;
  const AnthropometricVector y =
      AnthropometricDimensions(shape, gradient != nullptr ? &J : nullptr);
  AnthropometricVector d_e_d_y = AnthropometricVector::Zero();
  for (std::size_t k = 0; k < kAnthropometricGroups.size(); ++k) {
    const AnthropometricGroup& g = kAnthropometricGroups[k];
    const Eigen::MatrixXd sigma = prior.covariance.block(g.begin, g.begin, g.size, g.size);
    const Eigen::VectorXd diff = y.segment(g.begin, g.size) - prior.mean.segment(g.begin, g.size);
    const Eigen::VectorXd sigma_inv_diff = sigma.llt().solve(diff);
    const double d = std::sqrt(std::max(0.0, diff.dot(sigma_inv_diff)));
    t.mahalanobis[k] = d;
    const double excess = std::max(0.0, d - prior.threshold);
    t.gaussian += excess * excess;
    // (S10): d/dy (d - 3)^2 = 2 (d - 3) Sigma^-1 (y - mu) / d (d > 3 > 0
    // whenever excess > 0, unless the threshold is 0).
    if (gradient != nullptr && excess > 0 && d > 0) {
      d_e_d_y.segment(g.begin, g.size) = (2 * excess / d) * sigma_inv_diff;
    }
  }
  if (gradient != nullptr) *gradient += J.transpose() * d_e_d_y;
  if (terms != nullptr) *terms = t;
  return t.total();
}

double ShapePenalty(const ShapePrior& prior, const sq::BodyShape& shape,
                    sq::BodyShape::Vector* gradient, ShapePenaltyTerms* terms) {
  return ShapePenalty(prior, shape.AsVector(), gradient, terms);
}

// ---------------------------------------------------------------------------

double ShapeVertexError(const sq::BodyShape& a, const sq::BodyShape& b) {
  std::string why;
  if (!a.IsValid(&why)) throw std::invalid_argument("ShapeVertexError: invalid shape a: " + why);
  if (!b.IsValid(&why)) throw std::invalid_argument("ShapeVertexError: invalid shape b: " + why);
  const sq::SurfaceSampling grid =
      sq::SampleLinearGrid(sq::kModelVertexGridU, sq::kModelVertexGridV);
  const sq::FullBodyPose canonical = sq::FullBodyPose::Canonical();
  const sq::PosedBody posed_a = sq::PoseBody(a, canonical);
  const sq::PosedBody posed_b = sq::PoseBody(b, canonical);
  double sum = 0;
  for (int p = 0; p < sq::kNumFullBodyParts; ++p) {
    const sq::Part part = static_cast<sq::Part>(p);
    const sq::SuperquadricParams& sa = a.OfPart(part);
    const sq::SuperquadricParams& sb = b.OfPart(part);
    for (const Eigen::Vector2d& uv : grid.uv) {
      const Eigen::Vector3d xa =
          posed_a.world_from_primitive[p] * sq::SurfacePoint(sa, uv.x(), uv.y());
      const Eigen::Vector3d xb =
          posed_b.world_from_primitive[p] * sq::SurfacePoint(sb, uv.x(), uv.y());
      sum += (xa - xb).norm();
    }
  }
  return sum / (static_cast<double>(sq::kNumFullBodyParts) * grid.NumVertices());
}

}  // namespace mvpose::adapt
