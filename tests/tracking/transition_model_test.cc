#include "mvpose/tracking/transition_model.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <vector>

#include <gtest/gtest.h>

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
