// Tests of the pose distance (Q10) and the model vertex error (Q11).
#include "mvpose/sq/metrics.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <string>

#include <Eigen/Geometry>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "mvpose/sq/body.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/pose.h"
#include "mvpose/sq/superquadric.h"
#include "test_utils.h"

namespace mvpose::sq {
namespace {

using ::mvpose::testing::TestSeed;
constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
namespace pi = pose_index;

UpperBodyPose RandomPose(std::mt19937& rng) {
  std::uniform_real_distribution<double> angle(-3.0, 3.0);
  std::uniform_real_distribution<double> pos(-2.0, 2.0);
  UpperBodyPose pose;
  for (int i = 0; i < 3; ++i) pose[i] = pos(rng);
  for (int i = 3; i < kUpperBodyPoseDim; ++i) pose[i] = angle(rng);
  pose[pi::kHeadTheta] = kFixedHeadTheta;
  return pose;
}

FullBodyPose RandomFullPose(std::mt19937& rng) {
  FullBodyPose pose = RandomPose(rng).ToFullBody();
  std::uniform_real_distribution<double> angle(-3.0, 3.0);
  for (int i = kUpperBodyPoseDim; i < kFullBodyPoseDim; ++i) pose[i] = angle(rng);
  return pose;
}

BodyShape RandomShape(std::mt19937& rng) {
  std::uniform_real_distribution<double> factor(0.8, 1.2);
  std::uniform_real_distribution<double> shift(-0.1, 0.1);
  BodyShape shape = BodyShape::Generic();
  for (SuperquadricParams& s : shape.parts) {
    s.a1 *= factor(rng);
    s.a2 *= factor(rng);
    s.a3 *= factor(rng);
    s.e1 = std::clamp(s.e1 + shift(rng), 0.1, 1.0);
    s.e2 = std::clamp(s.e2 + shift(rng), 0.1, 1.0);
    s.tx = std::clamp(s.tx + shift(rng), -1.0, 1.0);
    s.ty = std::clamp(s.ty + shift(rng), -1.0, 1.0);
  }
  return shape;
}

// ---------------------------------------------------------------------------
// Pose distance (Q10)

TEST(PoseDistance, ZeroForTheSamePose) {
  std::mt19937 rng(TestSeed());
  const BodyShape shape = BodyShape::Generic();
  for (int trial = 0; trial < 20; ++trial) {
    const UpperBodyPose pose = RandomPose(rng);
    EXPECT_EQ(PoseDistance(shape, pose, pose), 0.0);
    const PosedBody body = PoseBody(shape, pose);
    EXPECT_EQ(PoseDistance(body, body), 0.0);
  }
}

TEST(PoseDistance, PureTranslationGivesItsLength) {
  std::mt19937 rng(TestSeed());
  std::uniform_real_distribution<double> offset(-1.0, 1.0);
  const BodyShape shape = BodyShape::Generic();
  for (int trial = 0; trial < 20; ++trial) {
    const UpperBodyPose a = RandomPose(rng);
    UpperBodyPose b = a;
    const Eigen::Vector3d t(offset(rng), offset(rng), offset(rng));
    b.set_position(a.position() + t);
    EXPECT_NEAR(PoseDistance(shape, a, b), t.norm(), 1e-12);
    for (double d : LocationDistances(PoseBody(shape, a), PoseBody(shape, b))) {
      EXPECT_NEAR(d, t.norm(), 1e-12);
    }
  }
}

TEST(PoseDistance, SymmetricAndMatchesLocations) {
  std::mt19937 rng(TestSeed());
  const BodyShape shape = BodyShape::Generic();
  for (int trial = 0; trial < 20; ++trial) {
    const UpperBodyPose a = RandomPose(rng);
    const UpperBodyPose b = RandomPose(rng);
    const double d_ab = PoseDistance(shape, a, b);
    EXPECT_EQ(d_ab, PoseDistance(shape, b, a));
    EXPECT_GT(d_ab, 0.0);
    const PosedBody pa = PoseBody(shape, a), pb = PoseBody(shape, b);
    double sum = 0;
    for (int i = 0; i < kNumLocations; ++i) {
      const Location l = static_cast<Location>(i);
      sum += (pa.LocationOf(l) - pb.LocationOf(l)).norm();
    }
    EXPECT_NEAR(d_ab, sum / 8.0, 1e-15);
    // The full-body overload only looks at the 8 upper-body locations.
    FullBodyPose fa = RandomFullPose(rng);
    FullBodyPose fb = RandomFullPose(rng);
    fa.vector().head<kUpperBodyPoseDim>() = a.vector();
    fb.vector().head<kUpperBodyPoseDim>() = b.vector();
    EXPECT_NEAR(PoseDistance(shape, fa, fb), d_ab, 1e-12);
  }
}

TEST(PoseDistance, ElbowRotationMovesOnlyTheWrist) {
  // Bending the left elbow by delta swings the wrist on a circle of radius
  // L = 2 a3 (lower arm) about the elbow: the chord is 2 L sin(delta / 2).
  const BodyShape shape = BodyShape::Generic();
  const double L = 2.0 * shape[PartType::kLowerArm].a3;
  UpperBodyPose a = UpperBodyPose::Canonical(Eigen::Vector3d(0.5, 0.2, 3.0));
  a[pi::kLeftShoulderPhi] = 20 * kDeg;
  a[pi::kLeftElbow] = 10 * kDeg;
  for (double delta_deg : {5.0, 30.0, 90.0}) {
    UpperBodyPose b = a;
    b[pi::kLeftElbow] += delta_deg * kDeg;
    const double chord = 2.0 * L * std::sin(0.5 * delta_deg * kDeg);
    const auto d = LocationDistances(PoseBody(shape, a), PoseBody(shape, b));
    for (int i = 0; i < kNumLocations; ++i) {
      const double expected = i == static_cast<int>(Location::kLeftWrist) ? chord : 0.0;
      EXPECT_NEAR(d[i], expected, 1e-12) << Name(static_cast<Location>(i));
    }
    EXPECT_NEAR(PoseDistance(shape, a, b), chord / 8.0, 1e-12);
  }
}

// ---------------------------------------------------------------------------
// Model vertex error (Q11)

TEST(ModelVertexError, ZeroForTheSameShapeAndSymmetric) {
  std::mt19937 rng(TestSeed());
  const BodyShape generic = BodyShape::Generic();
  EXPECT_EQ(ModelVertexError(generic, generic), 0.0);
  for (int trial = 0; trial < 5; ++trial) {
    const BodyShape a = RandomShape(rng);
    const BodyShape b = RandomShape(rng);
    EXPECT_EQ(ModelVertexError(a, a), 0.0);
    const double e_ab = ModelVertexError(a, b);
    EXPECT_GT(e_ab, 0.0);
    EXPECT_NEAR(e_ab, ModelVertexError(b, a), 1e-15);
  }
}

TEST(PosedVertexError, ATranslationMovesEveryVertexByItsLengthAndCanonicalIsTheModelError) {
  std::mt19937 rng(TestSeed());
  const BodyShape a = RandomShape(rng);
  const BodyShape b = RandomShape(rng);
  const UpperBodyPose canonical = UpperBodyPose::Canonical();
  EXPECT_EQ(PosedVertexError(a, canonical, b, canonical), ModelVertexError(a, b));
  const UpperBodyPose moved = UpperBodyPose::Canonical(Eigen::Vector3d(0.03, -0.04, 0.0));
  EXPECT_NEAR(PosedVertexError(a, canonical, a, moved), 0.05, 1e-12);
  UpperBodyPose bent = canonical;
  bent[pose_index::kLeftElbow] += 0.5;
  const double e = PosedVertexError(a, canonical, a, bent);
  EXPECT_GT(e, 0.0);
  EXPECT_NEAR(e, PosedVertexError(a, bent, a, canonical), 1e-15);
  EXPECT_EQ(ModelVertexError(a, a), 0.0);  // the shape error alone sees no pose
}

// Mean distance of the grid vertices of the canonical upper body from the
// root, computed here from the kinematics and the surface directly.
double MeanVertexNorm(const BodyShape& shape, int num_u, int num_v) {
  const PosedBody body = PoseBody(shape, UpperBodyPose::Canonical());
  double sum = 0;
  int count = 0;
  for (int p = 0; p < kNumUpperBodyParts; ++p) {
    const Part part = static_cast<Part>(p);
    for (int i = 0; i < num_u; ++i) {
      const double u = -kPi / 2 + kPi * i / (num_u - 1);
      const int nv = (i == 0 || i == num_u - 1) ? 1 : num_v;
      for (int j = 0; j < nv; ++j) {
        const double v = nv == 1 ? 0.0 : -kPi + 2 * kPi * j / num_v;
        sum += (body.WorldFromPrimitive(part) * SurfacePoint(shape.OfPart(part), u, v)).norm();
        ++count;
      }
    }
  }
  return sum / count;
}

TEST(ModelVertexError, UniformScalingGrowsLinearly) {
  // Scaling every length by (1 + delta) scales the canonical body about its
  // root (joint offsets are linear in the lengths), so each vertex x moves
  // by delta |x|: the error is delta times the mean vertex distance.
  const BodyShape a = BodyShape::Generic();
  const double mean_norm = MeanVertexNorm(a, kModelVertexGridU, kModelVertexGridV);
  ASSERT_GT(mean_norm, 0.2);
  double previous = 0;
  for (double delta : {0.01, 0.03, 0.1}) {
    BodyShape b = a;
    for (SuperquadricParams& s : b.parts) {
      s.a1 *= 1 + delta;
      s.a2 *= 1 + delta;
      s.a3 *= 1 + delta;
    }
    const double e = ModelVertexError(a, b);
    EXPECT_NEAR(e, delta * mean_norm, 1e-9 * mean_norm) << delta;
    EXPECT_GT(e, previous);
    previous = e;
  }
}

TEST(ModelVertexError, LongerForearmShiftsTheHandsRigidly) {
  // Lengthening the lower arm by 2 delta (a3 += delta) moves each hand by
  // 2 delta along the arm, and stretches the lower arm vertex z by delta
  // (1 + Su^e1) in its frame; the rest of the body is unchanged.
  const BodyShape a = BodyShape::Generic();
  const double delta = 0.01;
  BodyShape b = a;
  b[PartType::kLowerArm].a3 += delta;
  const int nu = kModelVertexGridU, nv = kModelVertexGridV;
  const int per_part = 2 + (nu - 2) * nv;
  // Hand vertices: uniform shift 2 delta. Lower-arm vertex (u, v): the centre
  // moves by delta and z by delta Su^e1 along the same axis: |delta (1 + Su^e1)|.
  const double e1 = a[PartType::kLowerArm].e1;
  double lower_arm_sum = 0;
  for (int i = 0; i < nu; ++i) {
    const double u = -kPi / 2 + kPi * i / (nu - 1);
    const int count = (i == 0 || i == nu - 1) ? 1 : nv;
    const double su = std::copysign(std::pow(std::abs(std::sin(u)), e1), std::sin(u));
    lower_arm_sum += count * std::abs(delta * (1 + su));
  }
  const double expected =
      (2 * per_part * 2 * delta + 2 * lower_arm_sum) / (kNumUpperBodyParts * per_part);
  // Tapering scales x, y with (1 + t Su^e1): unchanged, since Su^e1 is the same.
  EXPECT_NEAR(ModelVertexError(a, b), expected, 1e-12);
}

TEST(ModelVertexError, RejectsBadInput) {
  const BodyShape a = BodyShape::Generic();
  BodyShape bad = a;
  bad[PartType::kHead].e1 = 0;
  EXPECT_THROW(ModelVertexError(a, bad), std::invalid_argument);
  EXPECT_THROW(ModelVertexError(bad, a), std::invalid_argument);
  EXPECT_THROW(ModelVertexError(a, a, 2, 10), std::invalid_argument);
  EXPECT_THROW(ModelVertexError(a, a, 10, 2), std::invalid_argument);
}

}  // namespace
}  // namespace mvpose::sq
