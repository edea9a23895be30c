#include "mvpose/exemplar/pose_space.h"

#include <algorithm>
#include <cmath>
#include <iostream>
#include <numbers>
#include <random>
#include <set>

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include "mvpose/sq/collision.h"
#include "mvpose/sq/kinematics.h"
#include "test_utils.h"

namespace mvpose::exemplar {
namespace {

namespace pi = sq::pose_index;
constexpr double kDeg = std::numbers::pi / 180.0;

// Brute force over the raw product: the rules on both arms, then the full
// collision test of the posed upper body.
std::vector<std::uint64_t> BruteForceAllowable(const PoseSpace& space) {
  const PoseSpaceOptions& o = space.options();
  std::unique_ptr<sq::CollisionChecker> checker;
  if (o.collision_filter) {
    sq::CollisionOptions co;
    co.margin = o.collision_margin;
    co.spacing = o.collision_spacing;
    checker = std::make_unique<sq::CollisionChecker>(space.shape(), co);
  }
  std::vector<std::uint64_t> keys;
  for (std::uint64_t key = 0; key < space.RawSize(); ++key) {
    const sq::UpperBodyPose p = space.PoseOf(key);
    if (!space.ArmAllowedByRules(p[pi::kLeftShoulderPhi], p[pi::kLeftShoulderTheta], p[pi::kLeftShoulderPsi],
                                 p[pi::kLeftElbow]) ||
        !space.ArmAllowedByRules(p[pi::kRightShoulderPhi], p[pi::kRightShoulderTheta],
                                 p[pi::kRightShoulderPsi], p[pi::kRightElbow])) {
      continue;
    }
    if (checker && checker->Collides(sq::PoseBody(space.shape(), p))) continue;
    keys.push_back(key);
  }
  return keys;
}

void ExpectGrid(const AngleGrid& g, double min_deg, double max_deg, int values) {
  EXPECT_DOUBLE_EQ(g.min_deg, min_deg);
  EXPECT_DOUBLE_EQ(g.max_deg, max_deg);
  EXPECT_EQ(g.values, values);
}

TEST(PoseSpaceOptions, ReferenceIsTableA1) {
  const PoseSpaceOptions o = PoseSpaceOptions::Preset("reference");
  ExpectGrid(o.torso_phi, 75, 90, 3);
  ExpectGrid(o.torso_theta, 80, 100, 3);
  ExpectGrid(o.torso_psi, -180, 157.5, 16);
  ExpectGrid(o.head_phi, -30, 0, 2);
  ExpectGrid(o.head_psi, -30, 30, 3);
  ExpectGrid(o.shoulder_phi, -45, 144, 8);
  ExpectGrid(o.shoulder_theta, 15, 148, 8);
  ExpectGrid(o.shoulder_psi, -80, 100, 9);
  ExpectGrid(o.elbow, 0, 140, 6);
  // Round steps of Table A.1.
  EXPECT_DOUBLE_EQ(o.torso_psi.StepDeg(), 22.5);
  EXPECT_DOUBLE_EQ(o.shoulder_phi.StepDeg(), 27);
  EXPECT_DOUBLE_EQ(o.shoulder_theta.StepDeg(), 19);
  EXPECT_DOUBLE_EQ(o.shoulder_psi.StepDeg(), 22.5);
  EXPECT_DOUBLE_EQ(o.elbow.StepDeg(), 28);
  ASSERT_EQ(o.arm_rules.size(), 3u);
  EXPECT_TRUE(o.IsValid());
  const PoseSpace space(o, sq::BodyShape::Generic());
  EXPECT_EQ(space.RawSize(), 144ull * 6ull * 3456ull * 3456ull);
}

TEST(PoseSpaceOptions, UnknownPresetAndInvalidOptionsThrow) {
  EXPECT_THROW(PoseSpaceOptions::Preset("huge"), std::invalid_argument);
  PoseSpaceOptions o = PoseSpaceOptions::Preset("tiny");
  o.elbow.values = 0;
  std::string why;
  EXPECT_FALSE(o.IsValid(&why));
  EXPECT_NE(why.find("elbow"), std::string::npos) << why;
  EXPECT_THROW(PoseSpace(o, sq::BodyShape::Generic()), std::invalid_argument);
  o = PoseSpaceOptions::Preset("tiny");
  o.torso_psi = {-180, 180, 17};  // both ends of the circle
  EXPECT_FALSE(o.IsValid(&why));
  EXPECT_NE(why.find("torso_psi"), std::string::npos) << why;
}

TEST(PoseSpaceOptions, JsonRoundTrip) {
  for (const char* name : {"tiny", "default", "reference"}) {
    const PoseSpaceOptions o = PoseSpaceOptions::Preset(name);
    const PoseSpaceOptions r = PoseSpaceOptions::FromJson(o.ToJson(), "test.json");
    EXPECT_EQ(r.preset, o.preset);
    EXPECT_EQ(r.ToJson(), o.ToJson());
    ASSERT_EQ(r.arm_rules.size(), o.arm_rules.size());
    for (std::size_t i = 0; i < o.arm_rules.size(); ++i) {
      EXPECT_EQ(r.arm_rules[i].name, o.arm_rules[i].name);
      EXPECT_EQ(r.arm_rules[i].c_elbow, o.arm_rules[i].c_elbow);
      EXPECT_EQ(r.arm_rules[i].if_psi_above_deg, o.arm_rules[i].if_psi_above_deg);
    }
    EXPECT_EQ(r.shoulder_theta.max_deg, o.shoulder_theta.max_deg);
  }
  // Errors name the source and the field.
  std::string text = PoseSpaceOptions::Preset("tiny").ToJson();
  text.replace(text.find("\"values\": 3"), 11, "\"values\": \"3\"");
  try {
    PoseSpaceOptions::FromJson(text, "space.json");
    FAIL() << "expected an exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("space.json"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(".values"), std::string::npos) << e.what();
  }
  EXPECT_THROW(PoseSpaceOptions::FromJson("{\"format\": \"mvpose.pose_space\", \"bogus\": 1}", "x"),
               std::runtime_error);
}

TEST(PoseSpace, PresetSizesAreInTheirBands) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  const PoseSpace tiny(PoseSpaceOptions::Preset("tiny"), shape);
  const PoseSpace::Report rt = tiny.Count();
  std::cout << "tiny:\n" << rt.ToString() << std::endl;
  EXPECT_GE(rt.allowable, 5000u);
  EXPECT_LE(rt.allowable, 20000u);
  const PoseSpace def(PoseSpaceOptions::Preset("default"), shape);
  const PoseSpace::Report rd = def.Count();
  std::cout << "default:\n" << rd.ToString() << std::endl;
  EXPECT_GE(rd.allowable, 150000u);
  EXPECT_LE(rd.allowable, 300000u);
  for (const auto* r : {&rt, &rd}) {
    EXPECT_EQ(r->raw, r->rejected_by_rules + r->rejected_by_collision + r->allowable);
    EXPECT_GT(r->rejected_by_collision, 0u);  // the collision filter does something
    for (const auto& [name, n] : r->arm_configs_rejected_by_rule) {
      EXPECT_GT(n, 0u) << name << " never binds";
    }
  }
}

TEST(PoseSpace, ReferenceCount) {
  const PoseSpace ref(PoseSpaceOptions::Preset("reference"), sq::BodyShape::Generic());
  const PoseSpace::Report r = ref.Count();
  std::cout << "reference:\n" << r.ToString() << std::endl;
  EXPECT_EQ(r.raw, 144ull * 6ull * 3456ull * 3456ull);
  EXPECT_EQ(r.arm_configs, 3456u);
  ASSERT_EQ(r.arm_configs_rejected_by_rule.size(), 3u);
  // A.1 line 1 as printed cannot bind (theta_s <= 148 < 310).
  EXPECT_EQ(r.arm_configs_rejected_by_rule[0].second, 0u);
  EXPECT_GT(r.arm_configs_rejected_by_rule[1].second, 0u);
  EXPECT_GT(r.arm_configs_rejected_by_rule[2].second, 0u);
  EXPECT_EQ(r.raw, r.rejected_by_rules + r.rejected_by_collision + r.allowable);
  // The torso angles never change a filter: the count is a multiple of 144.
  EXPECT_EQ(r.allowable % 144u, 0u);
  EXPECT_THROW(ref.EnumerateAllowable(), std::runtime_error);  // 2.5e9 keys: Count() only
  // The N* top-level exemplars of the reference grid.
  const std::vector<std::uint64_t> coarse = ref.CoarseAllowable(20000);
  std::cout << "reference CoarseAllowable(20000): " << coarse.size() << " poses" << std::endl;
  EXPECT_GE(coarse.size(), 20000u / 3);
  EXPECT_LE(coarse.size(), 20000u * 3);
  EXPECT_TRUE(std::is_sorted(coarse.begin(), coarse.end()));
  // Spot check: the coarse keys are allowable (rules and the full collision test).
  const sq::CollisionChecker checker(ref.shape());
  for (std::size_t i = 0; i < coarse.size(); i += 97) {
    const sq::UpperBodyPose p = ref.PoseOf(coarse[i]);
    EXPECT_TRUE(ref.ArmAllowedByRules(p.left_shoulder_phi(), p.left_shoulder_theta(), p.left_shoulder_psi(), p.left_elbow()));
    EXPECT_TRUE(ref.ArmAllowedByRules(p.right_shoulder_phi(), p.right_shoulder_theta(), p.right_shoulder_psi(), p.right_elbow()));
    EXPECT_FALSE(checker.Collides(sq::PoseBody(ref.shape(), p)));
  }
}

TEST(PoseSpace, EncodeDecodeRoundTrip) {
  const PoseSpace space(PoseSpaceOptions::Preset("reference"), sq::BodyShape::Generic());
  std::mt19937 rng(mvpose::testing::TestSeed());
  for (int trial = 0; trial < 1000; ++trial) {
    PoseSpace::Indices idx{};
    for (int i = 0; i < PoseSpace::kNumAngles; ++i) {
      idx[i] = static_cast<std::uint8_t>(std::uniform_int_distribution<int>(0, space.NumValues(i) - 1)(rng));
    }
    const std::uint64_t key = space.Encode(idx);
    ASSERT_LT(key, space.RawSize());
    EXPECT_EQ(space.Decode(key), idx);
    const std::uint64_t k2 = std::uniform_int_distribution<std::uint64_t>(0, space.RawSize() - 1)(rng);
    EXPECT_EQ(space.Encode(space.Decode(k2)), k2);
  }
  // Lexicographic order, first angle most significant; last key = raw - 1.
  PoseSpace::Indices a{}, b{};
  b[PoseSpace::kNumAngles - 1] = 1;
  a[0] = 1;
  EXPECT_EQ(space.Encode(b), 1u);
  EXPECT_GT(space.Encode(a), space.Encode(b));
  PoseSpace::Indices last{};
  for (int i = 0; i < PoseSpace::kNumAngles; ++i) last[i] = static_cast<std::uint8_t>(space.NumValues(i) - 1);
  EXPECT_EQ(space.Encode(last), space.RawSize() - 1);
  EXPECT_THROW(space.Decode(space.RawSize()), std::out_of_range);
  PoseSpace::Indices bad{};
  bad[2] = 16;
  EXPECT_THROW(space.Encode(bad), std::out_of_range);
}

TEST(PoseSpace, PoseOfUsesTheGridValues) {
  const PoseSpace space(PoseSpaceOptions::Preset("reference"), sq::BodyShape::Generic());
  PoseSpace::Indices idx{};
  idx[0] = 2;   // phi_t = 90
  idx[2] = 9;   // psi_t = -180 + 9 * 22.5 = 22.5
  idx[5] = 2;   // psi_h = 30
  idx[6] = 3;   // left phi_s = -45 + 81 = 36
  idx[11] = 7;  // right theta_s = 15 + 133 = 148
  idx[13] = 5;  // right elbow = 140
  const sq::UpperBodyPose p = space.PoseOf(space.Encode(idx));
  EXPECT_NEAR(p.torso_phi(), 90 * kDeg, 1e-12);
  EXPECT_NEAR(p.torso_theta(), 80 * kDeg, 1e-12);
  EXPECT_NEAR(p.torso_psi(), 22.5 * kDeg, 1e-12);
  EXPECT_NEAR(p.head_phi(), -30 * kDeg, 1e-12);
  EXPECT_DOUBLE_EQ(p.head_theta(), sq::kFixedHeadTheta);
  EXPECT_NEAR(p.head_psi(), 30 * kDeg, 1e-12);
  EXPECT_NEAR(p.left_shoulder_phi(), 36 * kDeg, 1e-12);
  EXPECT_NEAR(p.right_shoulder_theta(), 148 * kDeg, 1e-12);
  EXPECT_NEAR(p.right_elbow(), 140 * kDeg, 1e-12);
  EXPECT_NEAR(p.left_elbow(), 0.0, 1e-12);
  EXPECT_EQ(p.position(), Eigen::Vector3d::Zero());
}

TEST(PoseSpace, SnapReturnsTheNearestGridPose) {
  const PoseSpace space(PoseSpaceOptions::Preset("reference"), sq::BodyShape::Generic());
  std::mt19937 rng(mvpose::testing::TestSeed());
  std::uniform_real_distribution<double> u(-0.45, 0.45);
  for (int trial = 0; trial < 500; ++trial) {
    const std::uint64_t key = std::uniform_int_distribution<std::uint64_t>(0, space.RawSize() - 1)(rng);
    sq::UpperBodyPose p = space.PoseOf(key);
    EXPECT_EQ(space.Snap(p), key);
    // Perturbed by less than half a step per angle.
    for (int i = 0; i < PoseSpace::kNumAngles; ++i) {
      p[PoseSpace::PoseIndexOfAngle()[i]] += u(rng) * space.Grid(i).StepDeg() * kDeg;
    }
    p.set_position(Eigen::Vector3d(1, 2, 3));
    EXPECT_EQ(space.Snap(p), key);
  }
  // psi_t wraps: 175 degrees is 5 degrees from -180 (index 0), 17.5 from 157.5.
  sq::UpperBodyPose p = space.PoseOf(0);
  p[pi::kTorsoPsi] = 175 * kDeg;
  EXPECT_EQ(space.Decode(space.Snap(p))[2], 0);
  p[pi::kTorsoPsi] = 170 * kDeg;  // 12.5 from 157.5 (index 15), 10 from 180
  EXPECT_EQ(space.Decode(space.Snap(p))[2], 0);
  p[pi::kTorsoPsi] = 165 * kDeg;
  EXPECT_EQ(space.Decode(space.Snap(p))[2], 15);
  p[pi::kTorsoPsi] = -190 * kDeg;  // = 170
  EXPECT_EQ(space.Decode(space.Snap(p))[2], 0);
  // Values beyond a range snap to its end.
  p[pi::kLeftElbow] = 175 * kDeg;
  EXPECT_EQ(space.Decode(space.Snap(p))[9], 5);
}

TEST(PoseSpace, ShiftHeading) {
  const PoseSpace space(PoseSpaceOptions::Preset("default"), sq::BodyShape::Generic());
  PoseSpace::Indices idx{};
  idx[6] = 2;
  idx[12] = 1;
  const std::uint64_t key = space.Encode(idx);  // psi_t index 0 = -180
  auto psi_index = [&](double delta_deg) { return space.Decode(space.ShiftHeading(key, delta_deg * kDeg))[2]; };
  EXPECT_EQ(psi_index(22.5), 1);
  EXPECT_EQ(psi_index(-22.5), 15);  // wraps
  EXPECT_EQ(psi_index(10), 0);
  EXPECT_EQ(psi_index(12), 1);
  EXPECT_EQ(psi_index(360), 0);
  EXPECT_EQ(psi_index(180 + 3 * 360), 8);
  EXPECT_EQ(psi_index(-100), 12);  // -280 = 80 degrees: (80 + 180) / 22.5 = 11.6 -> 12
  PoseSpace::Indices shifted = space.Decode(space.ShiftHeading(key, 45 * kDeg));
  EXPECT_EQ(shifted[2], 2);
  shifted[2] = 0;
  EXPECT_EQ(shifted, idx);  // nothing else changes
}

TEST(PoseSpace, ArmRules) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  const PoseSpace def(PoseSpaceOptions::Preset("default"), shape);    // guessed line 1
  const PoseSpace ref(PoseSpaceOptions::Preset("reference"), shape);  // printed line 1
  int rule = -2;
  auto allowed = [&](const PoseSpace& s, double phi, double theta, double psi, double elbow) {
    return s.ArmAllowedByRules(phi * kDeg, theta * kDeg, psi * kDeg, elbow * kDeg, &rule);
  };
  EXPECT_TRUE(allowed(def, 0, 90, 0, 0));
  EXPECT_EQ(rule, -1);
  // Line 1 (guessed): theta_s <= 310 - 1.5 theta_e: at theta_e = 120, theta_s <= 130.
  EXPECT_FALSE(allowed(def, 0, 140, 0, 120));
  EXPECT_EQ(rule, 0);
  EXPECT_TRUE(allowed(def, 0, 125, 0, 120));
  EXPECT_TRUE(allowed(ref, 0, 148, 0, 140));  // as printed it never binds
  // Line 2: theta_s <= 110 - 0.5 psi_s where psi_s > 40: at psi_s = 60, theta_s <= 80.
  EXPECT_FALSE(allowed(ref, 120, 90, 60, 0));
  EXPECT_EQ(rule, 1);
  EXPECT_TRUE(allowed(ref, 120, 75, 60, 0));
  EXPECT_TRUE(allowed(ref, 120, 105, 40, 0));  // not applied at psi_s = 40
  // Line 3: phi_s >= 3 psi_s - 160: at psi_s = 80, phi_s >= 80.
  EXPECT_FALSE(allowed(ref, 50, 30, 80, 0));
  EXPECT_EQ(rule, 2);
  EXPECT_TRUE(allowed(ref, 100, 30, 80, 0));
  EXPECT_FALSE(allowed(ref, -45, 30, 39, 0));  // line 3 binds without the psi condition
  EXPECT_EQ(rule, 2);
}

// A custom space where the left/right arm can point through the body.
PoseSpaceOptions ThroughTheBodyOptions() {
  PoseSpaceOptions o = PoseSpaceOptions::Preset("tiny");
  o.preset = "custom";
  o.torso_psi = {0, 0, 1};
  o.shoulder_phi = {0, 180, 2};  // 0 lateral (T-pose), 180 medial: through the chest
  o.shoulder_theta = {90, 90, 1};
  o.shoulder_psi = {0, 0, 1};
  o.elbow = {0, 0, 1};
  o.arm_rules.clear();
  return o;
}

TEST(PoseSpace, CollisionFilterRejectsAnArmThroughTheTorso) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  PoseSpaceOptions o = ThroughTheBodyOptions();
  const PoseSpace space(o, shape);
  const std::vector<std::uint64_t> keys = space.EnumerateAllowable();
  ASSERT_EQ(keys.size(), 1u);
  const sq::UpperBodyPose p = space.PoseOf(keys[0]);
  EXPECT_NEAR(p.left_shoulder_phi(), 0.0, 1e-12);
  EXPECT_NEAR(p.right_shoulder_phi(), 0.0, 1e-12);
  // The rejected arm really intersects the torso.
  sq::UpperBodyPose through = sq::UpperBodyPose::Canonical();
  through[pi::kLeftShoulderPhi] = std::numbers::pi;
  const sq::CollisionChecker checker(shape);
  EXPECT_TRUE(checker.PairCollides(sq::PoseBody(shape, through), sq::Part::kTorso, sq::Part::kLeftLowerArm));
  o.collision_filter = false;
  EXPECT_EQ(PoseSpace(o, shape).EnumerateAllowable().size(), 4u);
  const PoseSpace::Report r = space.Count();
  EXPECT_EQ(r.allowable, 1u);
  EXPECT_EQ(r.rejected_by_collision, 3u);
}

TEST(PoseSpace, EnumerateAllowableEqualsBruteForce) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  // tiny, and a space with two head configurations, a torso lean and arms
  // that reach each other and the head (all collision kinds).
  PoseSpaceOptions mixed = PoseSpaceOptions::Preset("tiny");
  mixed.preset = "custom";
  mixed.torso_phi = {75, 90, 2};
  mixed.torso_psi = {0, 90, 2};
  mixed.head_phi = {-30, 0, 2};
  mixed.head_psi = {-30, 30, 2};
  mixed.shoulder_phi = {60, 150, 3};
  mixed.shoulder_theta = {90, 150, 2};
  mixed.shoulder_psi = {0, 90, 2};
  mixed.elbow = {0, 140, 3};
  for (const PoseSpaceOptions& o : {PoseSpaceOptions::Preset("tiny"), mixed}) {
    const PoseSpace space(o, shape);
    PoseSpace::Report report;
    std::uint64_t last_done = 0, calls = 0;
    const std::vector<std::uint64_t> keys =
        space.EnumerateAllowable(&report, [&](std::uint64_t done, std::uint64_t total) {
          EXPECT_LE(done, total);
          last_done = std::max(last_done, done);
          ++calls;
        });
    const std::vector<std::uint64_t> brute = BruteForceAllowable(space);
    EXPECT_EQ(keys, brute);
    EXPECT_TRUE(std::is_sorted(keys.begin(), keys.end()));
    EXPECT_EQ(report.allowable, keys.size());
    EXPECT_GT(report.rejected_by_collision, 0u);
    EXPECT_GT(calls, 0u);
    std::cout << o.preset << ": " << report.ToString() << std::endl;
  }
}

TEST(PoseSpace, EnumerateIsThreadCountIndependent) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  std::vector<std::uint64_t> one, many;
  {
    const PoseSpace space(PoseSpaceOptions::Preset("default"), shape);
    tbb::task_arena arena(1);
    arena.execute([&] { one = space.EnumerateAllowable(); });
  }
  {
    const PoseSpace space(PoseSpaceOptions::Preset("default"), shape);
    tbb::task_arena arena(4);
    arena.execute([&] { many = space.EnumerateAllowable(); });
  }
  EXPECT_EQ(one, many);
  EXPECT_FALSE(one.empty());
  EXPECT_EQ(one.size(), PoseSpace(PoseSpaceOptions::Preset("default"), shape).Count().allowable);
}

TEST(PoseSpace, CoarseAllowableIsAnAllowableSubsetOfAboutTheTarget) {
  const PoseSpace space(PoseSpaceOptions::Preset("default"), sq::BodyShape::Generic());
  const std::vector<std::uint64_t> all = space.EnumerateAllowable();
  for (std::uint64_t target : {200ull, 2000ull, 20000ull}) {
    const std::vector<std::uint64_t> coarse = space.CoarseAllowable(target);
    std::cout << "target " << target << ": " << coarse.size() << std::endl;
    EXPECT_GE(coarse.size(), target / 3);
    EXPECT_LE(coarse.size(), target * 3);
    EXPECT_TRUE(std::is_sorted(coarse.begin(), coarse.end()));
    EXPECT_TRUE(std::includes(all.begin(), all.end(), coarse.begin(), coarse.end()));
  }
  EXPECT_EQ(space.CoarseAllowable(all.size() + 10), all);
}

}  // namespace
}  // namespace mvpose::exemplar
