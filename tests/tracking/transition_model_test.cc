#include "mvpose/tracking/transition_model.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <numbers>
#include <random>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "mvpose/tracking/bvh.h"
#include "mvpose/tracking/retarget.h"
#include "test_utils.h"

namespace mvpose::tracking {
namespace {

std::filesystem::path SharedDir() {
  if (const char* s = std::getenv("MVPOSE_SHARED_DIR")) return s;
  return MVPOSE_SHARED_DIR;
}

// Locations moving with random per-frame steps of known size: every
// location takes a step of length scale * U(0, 1) (cm) in a random direction.
std::vector<LocationArray> RandomWalk(std::mt19937& rng, int frames) {
  std::uniform_real_distribution<double> u(0, 1);
  std::normal_distribution<double> g(0, 1);
  const double scale[sq::kNumLocations] = {2, 1, 3, 5, 8, 3, 5, 8};
  std::vector<LocationArray> out(frames);
  for (auto& p : out[0]) p.setZero();
  for (int f = 1; f < frames; ++f)
    for (int l = 0; l < sq::kNumLocations; ++l) {
      const Eigen::Vector3d dir = Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
      out[f][l] = out[f - 1][l] + 0.01 * scale[l] * u(rng) * dir;
    }
  return out;
}

double Quartile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  const double x = q * static_cast<double>(v.size() - 1);
  const auto i = static_cast<std::size_t>(x);
  return v[i] + (x - static_cast<double>(i)) * (v[std::min(i + 1, v.size() - 1)] - v[i]);
}

TEST(TransitionModel, BinsAreQuartilesAndDensitiesAreNormalised) {
  std::mt19937 rng(testing::TestSeed());
  const auto frames = RandomWalk(rng, 3001);
  TransitionModelTrainer trainer;
  trainer.AddLocations(frames, "walk");
  const TransitionModel m = trainer.Build();
  std::vector<double> sh, el;
  for (std::size_t f = 1; f < frames.size(); ++f)
    for (int side : {0, 3}) {
      sh.push_back(100 * (frames[f][2 + side] - frames[f - 1][2 + side]).norm());
      el.push_back(100 * (frames[f][3 + side] - frames[f - 1][3 + side]).norm());
    }
  for (int q = 0; q < 3; ++q) {
    EXPECT_NEAR(m.shoulder_limits_cm()[q], Quartile(sh, (q + 1) / 4.0), 1e-5 * m.shoulder_limits_cm()[q]);
    EXPECT_NEAR(m.elbow_limits_cm()[q], Quartile(el, (q + 1) / 4.0), 1e-5 * m.elbow_limits_cm()[q]);
  }
  // Each conditional holds a quarter of the 6000 arm samples (+-1 for ties at a limit).
  for (int b = 0; b < 4; ++b) {
    EXPECT_NEAR(m.density(TransitionModel::kElbowGivenShoulder + b).samples, 1500, 1);
    EXPECT_NEAR(m.density(TransitionModel::kWristGivenElbow + b).samples, 1500, 1);
  }
  for (int d = 0; d < TransitionModel::kNumDensities; ++d) {
    // Integral over [0, 30 cm) by fine midpoint sums: 1 up to the floor's
    // share beyond the support, the smoothing's spill beyond 30 cm (none:
    // steps < 8 cm) and the 3-digit rounding of the stored histogram.
    double integral = 0;
    for (double x = 0.0005; x < 30; x += 0.001) integral += 0.001 * std::exp(m.density(d).LogDensity(x));
    EXPECT_NEAR(integral, 1.0, 0.01) << d;
  }
  // Torso steps are U(0, 2 cm): density ~0.5 per cm inside, the floor far outside.
  EXPECT_NEAR(std::exp(m.density(TransitionModel::kTorso).LogDensity(1.0)), 0.5, 0.1);
  EXPECT_NEAR(std::exp(m.density(TransitionModel::kTorso).LogDensity(20.0)), 1e-3 / 30, 1e-9);
  EXPECT_NEAR(std::exp(m.density(TransitionModel::kTorso).LogDensity(100.0)), 1e-3 / 30, 1e-12);
}

TEST(TransitionModel, LogTransitionIsTheProductOfItsFactors) {
  std::mt19937 rng(testing::TestSeed(3));
  const auto frames = RandomWalk(rng, 2001);
  TransitionModelTrainer trainer;
  trainer.AddLocations(frames, "walk");
  const TransitionModel m = trainer.Build();
  for (int f = 1; f < 30; ++f) {
    const LocationArray &a = frames[f - 1], &b = frames[f];
    auto d = [&](int l) { return 100 * (a[l] - b[l]).norm(); };
    double expected = m.density(TransitionModel::kTorso).LogDensity(d(0));
    for (int side : {0, 3}) {
      const double sh = d(2 + side), el = d(3 + side), wr = d(4 + side);
      expected += m.density(TransitionModel::kShoulder).LogDensity(sh) +
                  m.density(TransitionModel::kElbowGivenShoulder + TransitionModel::BinOf(sh, m.shoulder_limits_cm()))
                      .LogDensity(el) +
                  m.density(TransitionModel::kWristGivenElbow + TransitionModel::BinOf(el, m.elbow_limits_cm()))
                      .LogDensity(wr);
    }
    EXPECT_NEAR(m.LogTransition(a, b), expected, 1e-12);
    // The head does not count.
    LocationArray b2 = b;
    b2[1] += Eigen::Vector3d(0.5, 0, 0);
    EXPECT_EQ(m.LogTransition(a, b2), m.LogTransition(a, b));
  }
  const std::vector<LocationArray> prev(frames.begin(), frames.begin() + 5), next(frames.begin() + 1, frames.begin() + 8);
  const Eigen::MatrixXf table = m.LogTransitionMatrix(prev, next, 0.28);
  ASSERT_EQ(table.rows(), 5);
  ASSERT_EQ(table.cols(), 7);
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 7; ++j)
      EXPECT_FLOAT_EQ(table(i, j), static_cast<float>(0.28 * m.LogTransition(prev[i], next[j])));
}

TEST(TransitionModel, JsonRoundTrip) {
  std::mt19937 rng(testing::TestSeed(4));
  const auto frames = RandomWalk(rng, 1001);
  TransitionModelTrainer trainer;
  trainer.AddLocations(frames, "a/walk.bvh");
  const TransitionModel m = trainer.Build();
  const std::string json = m.ToJson();
  const TransitionModel r = TransitionModel::FromJson(json);
  EXPECT_EQ(r.ToJson(), json);
  EXPECT_EQ(r.provenance().sources.at(0).name, "a/walk.bvh");
  EXPECT_EQ(r.provenance().sources.at(0).frames, 1001);
  EXPECT_EQ(r.shoulder_limits_cm(), m.shoulder_limits_cm());
  for (int f = 1; f < 200; ++f) EXPECT_NEAR(r.LogTransition(frames[f - 1], frames[f]), m.LogTransition(frames[f - 1], frames[f]), 1e-12);
  EXPECT_THROW(TransitionModel::FromJson("{}"), std::runtime_error);
  EXPECT_THROW(TransitionModel::FromJson("{\"format\": \"mvpose.transition_model\", \"version\": 1}"), std::runtime_error);
  EXPECT_THROW(TransitionModel::FromJson("not json", "x.json"), std::runtime_error);
  EXPECT_THROW(TransitionModel().LogTransition(frames[0], frames[1]), std::runtime_error);
  TransitionModelTrainer empty;
  EXPECT_THROW(empty.Build(), std::runtime_error);
  MotionSequence seq;
  seq.fps = 30;
  EXPECT_THROW(empty.AddSequence(seq), std::invalid_argument);
}

// Mean log-likelihood of real next frames vs the same frame followed by a
// random other frame of the same clip; and the fraction of pairs in which
// the real next frame is the more likely.
void ExpectRealBeatsShuffled(const TransitionModel& m, const std::vector<MotionSequence>& test, std::uint32_t seed) {
  std::mt19937 rng(seed);
  double real = 0, shuffled = 0;
  long long wins = 0, n = 0;
  for (const MotionSequence& s : test) {
    std::uniform_int_distribution<std::size_t> pick(0, s.frames.size() - 1);
    for (std::size_t f = 1; f < s.frames.size(); ++f) {
      std::size_t g = pick(rng);
      while (g == f || g == f - 1) g = pick(rng);
      const double lr = m.LogTransition(s.frames[f - 1].locations, s.frames[f].locations);
      const double ls = m.LogTransition(s.frames[f - 1].locations, s.frames[g].locations);
      real += lr;
      shuffled += ls;
      wins += lr > ls;
      ++n;
    }
  }
  ASSERT_GT(n, 100);
  std::cout << "[ motion   ] " << n << " pairs: mean log p real " << real / n << ", shuffled " << shuffled / n
            << ", real more likely in " << 100.0 * wins / n << " %" << std::endl;
  EXPECT_GT(real / n, shuffled / n + 5.0);  // a factor > e^5 on average
  EXPECT_GT(static_cast<double>(wins) / n, 0.9);
}

TEST(TransitionModel, SharedMocapRealNextFramesBeatShuffledOnes) {
  const std::filesystem::path dir = SharedDir() / "data" / "mocap";
  if (!std::filesystem::exists(dir / "cmu-iclone")) GTEST_SKIP() << "no motion capture at " << dir << " (set MVPOSE_SHARED_DIR)";
  // Train on subjects 2, 3, 5, 6 and 131_01; test on subject 7 and 131_02 (held out).
  std::vector<std::filesystem::path> train;
  std::vector<MotionSequence> test;
  RetargetOptions ro;
  ro.fit_pose = false;
  for (const char* sub : {"cmu-iclone", "cmu-raw"})
    for (const auto& e : std::filesystem::directory_iterator(dir / sub)) {
      if (e.path().extension() != ".bvh") continue;
      const std::string name = e.path().filename().string();
      if (name.rfind("007_", 0) == 0 || name == "131_02.bvh") {
        test.push_back(Retarget(ReadBvh(e.path()), sq::BodyShape::Generic(), ro));
      } else {
        train.push_back(e.path());
      }
    }
  std::sort(train.begin(), train.end());
  ASSERT_GE(train.size(), 10u);
  ASSERT_GE(test.size(), 2u);
  const TransitionModel m = TrainTransitionModelFromBvh(train);
  std::cout << "[ motion   ] trained on " << train.size() << " clips: shoulder bins " << m.shoulder_limits_cm()[0]
            << " / " << m.shoulder_limits_cm()[1] << " / " << m.shoulder_limits_cm()[2] << " cm, elbow bins "
            << m.elbow_limits_cm()[0] << " / " << m.elbow_limits_cm()[1] << " / " << m.elbow_limits_cm()[2] << " cm"
            << std::endl;
  ExpectRealBeatsShuffled(m, test, testing::TestSeed());
}

// A body at `x` (metres, horizontal) facing `heading` (radians from +x):
// torso and shoulders only, the arms hanging below the shoulders.
LocationArray Body(const Eigen::Vector2d& x, double heading) {
  const Eigen::Vector3d c(x.x(), x.y(), 1.1);
  const Eigen::Vector3d left(-std::sin(heading), std::cos(heading), 0);  // the body's left
  LocationArray l;
  l[static_cast<int>(sq::Location::kTorsoCentre)] = c;
  l[static_cast<int>(sq::Location::kHeadCentre)] = c + Eigen::Vector3d(0, 0, 0.45);
  const int sh[2] = {static_cast<int>(sq::Location::kLeftShoulder), static_cast<int>(sq::Location::kRightShoulder)};
  const int el[2] = {static_cast<int>(sq::Location::kLeftElbow), static_cast<int>(sq::Location::kRightElbow)};
  const int wr[2] = {static_cast<int>(sq::Location::kLeftWrist), static_cast<int>(sq::Location::kRightWrist)};
  for (int s = 0; s < 2; ++s) {
    const Eigen::Vector3d side = (s == 0 ? 0.18 : -0.18) * left;
    l[sh[s]] = c + side + Eigen::Vector3d(0, 0, 0.2);
    l[el[s]] = c + side - Eigen::Vector3d(0, 0, 0.1);
    l[wr[s]] = c + side - Eigen::Vector3d(0, 0, 0.35);
  }
  return l;
}

TEST(TransitionModel, HeadingAngleIsZeroWalkingForwardsAndPiBackwards) {
  for (double heading : {0.0, 1.0, -2.5}) {
    const Eigen::Vector2d fwd(std::cos(heading), std::sin(heading)), side(-fwd.y(), fwd.x());
    const LocationArray a = Body(Eigen::Vector2d(0.3, -0.2), heading);
    double speed = -1;
    EXPECT_NEAR(TransitionModel::HeadingAngle(a, Body(Eigen::Vector2d(0.3, -0.2) + 0.05 * fwd, heading), &speed), 0,
                1e-9);
    EXPECT_NEAR(speed, 5.0, 1e-9);
    EXPECT_NEAR(TransitionModel::HeadingAngle(a, Body(Eigen::Vector2d(0.3, -0.2) - 0.03 * fwd, heading), &speed),
                std::numbers::pi, 1e-9);
    EXPECT_NEAR(speed, 3.0, 1e-9);
    EXPECT_NEAR(TransitionModel::HeadingAngle(a, Body(Eigen::Vector2d(0.3, -0.2) + 0.02 * side, heading)),
                std::numbers::pi / 2, 1e-9);
    // Standing still: no direction.
    EXPECT_NEAR(TransitionModel::HeadingAngle(a, a, &speed), std::numbers::pi / 2, 1e-12);
    EXPECT_EQ(speed, 0);
  }
}

// Walks at `step` cm per frame in the facing direction, turning slowly,
// and stands (`stand` frames) in between.
std::vector<LocationArray> WalkAndStand(std::mt19937& rng, int frames, double step_cm, int stand) {
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<LocationArray> out;
  Eigen::Vector2d x(0, 0);
  double heading = 0;
  for (int f = 0; f < frames; ++f) {
    const bool standing = (f / stand) % 2 == 1;
    heading += 0.05 * u(rng);
    if (!standing) x += 0.01 * step_cm * Eigen::Vector2d(std::cos(heading), std::sin(heading));
    out.push_back(Body(x, heading));
  }
  return out;
}

TEST(TransitionModel, HeadingDensityLearnsThatPeopleWalkForwards) {
  std::mt19937 rng(testing::TestSeed(9));
  const auto frames = WalkAndStand(rng, 2000, 6.0, 50);
  TransitionModelTrainer trainer;
  trainer.AddLocations(frames, "walk");
  const TransitionModel m = trainer.Build();
  ASSERT_TRUE(m.has_heading());
  long long samples = 0;
  for (int b = 0; b < kNumHeadingBins; ++b) {
    const HeadingDensity& d = m.heading_density(b);
    samples += d.samples;
    // A density over [0, pi] (trapezoid over the bin centres, ends held).
    double integral = 0;
    for (std::size_t k = 0; k < d.density.size(); ++k) integral += d.density[k] * d.bin_width_rad;
    EXPECT_NEAR(integral, 1.0, 0.03) << "bin " << b;
  }
  EXPECT_EQ(samples, 1999);
  // Fast: forwards is far more likely than backwards.
  const HeadingDensity& fast = m.heading_density(kNumHeadingBins - 1);
  EXPECT_GT(fast.LogDensity(0.0) - fast.LogDensity(std::numbers::pi), std::log(10.0));
  const LocationArray a = Body(Eigen::Vector2d(0, 0), 0.7);
  const Eigen::Vector2d step = 0.06 * Eigen::Vector2d(std::cos(0.7), std::sin(0.7));
  const LocationArray forwards = Body(step, 0.7);
  // The same displacement with the body turned around: walking backwards.
  const LocationArray turned_a = Body(Eigen::Vector2d(0, 0), 0.7 + std::numbers::pi);
  const LocationArray turned_b = Body(step, 0.7 + std::numbers::pi);
  EXPECT_GT(m.LogHeading(a, forwards), m.LogHeading(turned_a, turned_b) + std::log(10.0));
  // (T4) cannot tell the two apart.
  EXPECT_NEAR(m.LogTransition(a, forwards), m.LogTransition(turned_a, turned_b), 1e-9);
  // The matrix adds the weighted term.
  const std::vector<LocationArray> prev{a, turned_a}, next{forwards, turned_b};
  const Eigen::MatrixXf t = m.LogTransitionMatrix(prev, next, 0.28, 0.5);
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 2; ++j)
      EXPECT_FLOAT_EQ(t(i, j), static_cast<float>(0.28 * (m.LogTransition(prev[i], next[j]) +
                                                           0.5 * m.LogHeading(prev[i], next[j]))));
  // Training is deterministic (seeded noise).
  TransitionModelTrainer again;
  again.AddLocations(frames, "walk");
  EXPECT_EQ(again.Build().ToJson(), m.ToJson());
  // Without the term.
  TransitionTrainingOptions off;
  off.heading = false;
  TransitionModelTrainer plain(off);
  plain.AddLocations(frames, "walk");
  const TransitionModel p = plain.Build();
  EXPECT_FALSE(p.has_heading());
  EXPECT_EQ(p.LogHeading(a, forwards), 0.0);
  EXPECT_EQ(p.ToJson().find("\"heading\""), std::string::npos);
}

TEST(TransitionModel, HeadingSurvivesJsonAndVersionOneFilesLoadWithoutIt) {
  std::mt19937 rng(testing::TestSeed(10));
  const auto frames = WalkAndStand(rng, 600, 5.0, 40);
  TransitionModelTrainer trainer;
  trainer.AddLocations(frames, "walk");
  const TransitionModel m = trainer.Build();
  const std::string json = m.ToJson();
  const TransitionModel r = TransitionModel::FromJson(json, "m.json");
  ASSERT_TRUE(r.has_heading());
  EXPECT_EQ(r.ToJson(), json);
  EXPECT_EQ(r.heading_speed_limits_cm(), m.heading_speed_limits_cm());
  for (int f = 1; f < 300; ++f) EXPECT_NEAR(r.LogHeading(frames[f - 1], frames[f]), m.LogHeading(frames[f - 1], frames[f]), 1e-12);

  nlohmann::json j = nlohmann::json::parse(json);
  j.erase("heading");
  j["version"] = 1;
  const TransitionModel v1 = TransitionModel::FromJson(j.dump(), "old.json");
  EXPECT_FALSE(v1.has_heading());
  EXPECT_NEAR(v1.LogTransition(frames[0], frames[1]), m.LogTransition(frames[0], frames[1]), 1e-12);

  // A damaged heading object names the file and the field.
  auto message = [&](const std::function<void(nlohmann::json&)>& damage) {
    nlohmann::json d = nlohmann::json::parse(json);
    damage(d);
    try {
      TransitionModel::FromJson(d.dump(), "bad.json");
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  const std::string short_hist = message([](nlohmann::json& d) { d["heading"]["densities"][2]["histogram"].erase(0); });
  EXPECT_NE(short_hist.find("bad.json"), std::string::npos) << short_hist;
  EXPECT_NE(short_hist.find("heading.densities[2]"), std::string::npos) << short_hist;
  EXPECT_NE(message([](nlohmann::json& d) { d["heading"]["densities"][0]["histogram"][3] = -1; }).find("heading"),
            std::string::npos);
  EXPECT_NE(message([](nlohmann::json& d) { d["heading"]["speed_limits_cm"] = {3, 2, 1}; }).find("speed_limits"),
            std::string::npos);
  EXPECT_NE(message([](nlohmann::json& d) { d["heading"].erase("densities"); }).find("densities"), std::string::npos);
  EXPECT_NE(message([](nlohmann::json& d) { d["version"] = 3; }).find("version"), std::string::npos);
}

TEST(TransitionModel, DefaultModelIsEmbeddedWithItsProvenance) {
  const TransitionModel& m = DefaultTransitionModel();
  EXPECT_FALSE(m.empty());
  EXPECT_EQ(m.fps(), 20.0);
  EXPECT_GE(m.provenance().sources.size(), 1u);
  EXPECT_GT(m.provenance().total_frames, 1000);
  for (int q = 0; q < 2; ++q) {
    EXPECT_LT(m.shoulder_limits_cm()[q], m.shoulder_limits_cm()[q + 1]);
    EXPECT_LT(m.elbow_limits_cm()[q], m.elbow_limits_cm()[q + 1]);
  }
  // Standing still is far more likely than every location jumping 10 cm.
  LocationArray a, b;
  for (int l = 0; l < sq::kNumLocations; ++l) a[l] = b[l] = Eigen::Vector3d(0, 0, 1 + 0.1 * l);
  for (auto& p : b) p += Eigen::Vector3d(0.1, 0, 0);
  EXPECT_GT(m.LogTransition(a, a), m.LogTransition(a, b) + 5);
  // The walking-direction term: at a walking pace forwards beats backwards.
  ASSERT_TRUE(m.has_heading());
  const LocationArray s0 = Body(Eigen::Vector2d(0, 0), 0), s1 = Body(Eigen::Vector2d(0.06, 0), 0);
  const LocationArray t0 = Body(Eigen::Vector2d(0, 0), std::numbers::pi), t1 = Body(Eigen::Vector2d(0.06, 0), std::numbers::pi);
  EXPECT_GT(m.LogHeading(s0, s1), m.LogHeading(t0, t1) + 1.0);
}

TEST(TransitionModel, DefaultModelOnSharedMocap) {
  const std::filesystem::path path = SharedDir() / "data" / "mocap" / "cmu-raw" / "131_02.bvh";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "no motion capture at " << path;
  RetargetOptions ro;
  ro.fit_pose = false;
  ExpectRealBeatsShuffled(DefaultTransitionModel(), {Retarget(ReadBvh(path), sq::BodyShape::Generic(), ro)},
                          testing::TestSeed(8));
}

}  // namespace
}  // namespace mvpose::tracking
