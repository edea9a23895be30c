#include "mvpose/tracking/list_viterbi.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "test_utils.h"

namespace mvpose::tracking {
namespace {

constexpr double kNegInf = -std::numeric_limits<double>::infinity();

struct Trellis {
  std::vector<std::vector<double>> emission;   // per frame
  std::vector<Eigen::MatrixXf> transition;     // per frame (frame 0: empty)
};

// Random trellis; `integers` makes small integer scores (many exact ties),
// `forbid` the probability of a -infinity transition or emission.
Trellis RandomTrellis(std::mt19937& rng, int frames, int max_states, bool integers, double forbid) {
  Trellis t;
  std::uniform_int_distribution<int> count(1, max_states), small(-3, 0);
  std::uniform_real_distribution<double> real(-5, 0), u01(0, 1);
  auto value = [&]() { return u01(rng) < forbid ? kNegInf : (integers ? small(rng) : real(rng)); };
  int prev = 0;
  for (int f = 0; f < frames; ++f) {
    const int n = count(rng);
    std::vector<double> e(n);
    for (double& x : e) x = value();
    Eigen::MatrixXf m(f == 0 ? 0 : prev, f == 0 ? 0 : n);
    for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = static_cast<float>(value());
    // The all-zero path stays possible, so the decoding never restarts.
    if (e[0] == kNegInf) e[0] = -1;
    if (m.size() > 0 && m(0, 0) == -std::numeric_limits<float>::infinity()) m(0, 0) = -1;
    t.emission.push_back(e);
    t.transition.push_back(m);
    prev = n;
  }
  return t;
}

struct Path {
  double score;
  std::vector<int> states;
};

// Every path over frames [first, last], scored in the decoder's arithmetic
// order, sorted by the documented order: score descending, then the states
// compared from the last frame backwards.
std::vector<Path> AllPaths(const Trellis& t, int first, int last, double lambda) {
  std::vector<Path> paths;
  std::vector<int> s(last - first + 1, 0);
  while (true) {
    double score = t.emission[first][s[0]];
    for (int f = first + 1; f <= last; ++f) {
      const int i = s[f - first - 1], j = s[f - first];
      score = t.emission[f][j] + (score + lambda * static_cast<double>(t.transition[f](i, j)));
    }
    if (score != kNegInf) paths.push_back({score, s});
    int d = 0;
    while (d < static_cast<int>(s.size()) && ++s[d] == static_cast<int>(t.emission[first + d].size())) s[d++] = 0;
    if (d == static_cast<int>(s.size())) break;
  }
  std::sort(paths.begin(), paths.end(), [](const Path& a, const Path& b) {
    if (a.score != b.score) return a.score > b.score;
    return std::lexicographical_compare(a.states.rbegin(), a.states.rend(), b.states.rbegin(), b.states.rend());
  });
  return paths;
}

// Runs the decoder over the trellis and compares, after every frame, its K
// best with the brute force over the frames the mode defines.
void CheckAgainstBruteForce(const Trellis& t, const ListViterbiOptions& o, bool use_callback) {
  ListViterbi lv(o);
  for (int f = 0; f < static_cast<int>(t.emission.size()); ++f) {
    if (use_callback) {
      const Eigen::MatrixXf& m = t.transition[f];
      lv.AddFrameByCallback(t.emission[f], [&m](int i, int j) { return static_cast<double>(m(i, j)); });
    } else {
      lv.AddFrame(t.emission[f], t.transition[f]);
    }
    SCOPED_TRACE("frame " + std::to_string(f));
    const int first_window = std::max(0, f - o.window + 1);
    const int first_scored = o.mode == ViterbiWindowMode::kRerun ? first_window : 0;
    const std::vector<Path> all = AllPaths(t, first_scored, f, o.lambda);
    const std::vector<Trajectory> best = lv.Best(o.k);
    ASSERT_EQ(best.size(), std::min<std::size_t>(o.k, all.size()));
    for (std::size_t r = 0; r < best.size(); ++r) {
      SCOPED_TRACE("rank " + std::to_string(r));
      EXPECT_EQ(best[r].score, all[r].score);
      EXPECT_EQ(best[r].first_frame, first_window);
      const std::vector<int> expected(all[r].states.end() - (f - first_window + 1), all[r].states.end());
      EXPECT_EQ(best[r].states, expected);
    }
    const std::vector<double> scores = lv.BestScores(o.k);
    ASSERT_EQ(scores.size(), best.size());
    for (std::size_t r = 0; r < best.size(); ++r) EXPECT_EQ(scores[r], best[r].score);
    if (!all.empty()) {
      EXPECT_EQ(lv.CurrentState(), all[0].states.back());
      EXPECT_EQ(lv.BestScore(), all[0].score);
      const auto decision = lv.DelayedDecision();
      if (f >= o.delay) {
        ASSERT_TRUE(decision.has_value());
        EXPECT_EQ(decision->frame, f - o.delay);
        EXPECT_EQ(decision->state, all[0].states[f - o.delay - first_scored]);
      } else {
        EXPECT_FALSE(decision.has_value());
      }
    }
  }
}

TEST(ListViterbi, MatchesBruteForceOnRandomTrellises) {
  std::mt19937 rng(testing::TestSeed());
  for (int trial = 0; trial < 60; ++trial) {
    SCOPED_TRACE("trial " + std::to_string(trial));
    const bool integers = trial % 2 == 0;  // exact ties
    const Trellis t = RandomTrellis(rng, 6, 4, integers, trial % 3 == 0 ? 0.15 : 0.0);
    ListViterbiOptions o;
    o.k = 1 + trial % 9;  // from 1 to more than some trellises have paths
    o.window = 10;        // longer than the trellis: the window is never full
    o.lambda = integers ? 0.5 : 0.37;
    o.delay = trial % 4;
    o.parallel = trial % 2 == 1;
    o.mode = trial % 4 < 2 ? ViterbiWindowMode::kIncremental : ViterbiWindowMode::kRerun;
    CheckAgainstBruteForce(t, o, trial % 5 == 0);
  }
}

TEST(ListViterbi, SlidingWindowMatchesBruteForceInBothModes) {
  std::mt19937 rng(testing::TestSeed(777));
  for (int trial = 0; trial < 40; ++trial) {
    SCOPED_TRACE("trial " + std::to_string(trial));
    const bool integers = trial % 2 == 0;
    const Trellis t = RandomTrellis(rng, 8, 3, integers, 0.0);
    ListViterbiOptions o;
    o.k = 1 + trial % 12;
    o.window = 2 + trial % 3;  // shorter than the trellis
    o.lambda = 1.0;
    o.delay = trial % o.window;
    o.mode = trial % 4 < 2 ? ViterbiWindowMode::kIncremental : ViterbiWindowMode::kRerun;
    o.parallel = trial % 3 != 0;
    CheckAgainstBruteForce(t, o, false);
  }
}

TEST(ListViterbi, AllTiesFollowTheDocumentedOrder) {
  // Every path scores 0: the order is the states from the last frame back.
  ListViterbiOptions o;
  o.k = 50;
  o.delay = 0;
  ListViterbi lv(o);
  lv.AddFrame({0, 0}, Eigen::MatrixXf());
  lv.AddFrame({0, 0, 0}, Eigen::MatrixXf::Zero(2, 3));
  lv.AddFrame({0, 0}, Eigen::MatrixXf::Zero(3, 2));
  const auto best = lv.Best(50);
  ASSERT_EQ(best.size(), 12u);
  EXPECT_EQ(best[0].states, (std::vector<int>{0, 0, 0}));
  EXPECT_EQ(best[1].states, (std::vector<int>{1, 0, 0}));
  EXPECT_EQ(best[2].states, (std::vector<int>{0, 1, 0}));
  EXPECT_EQ(best[11].states, (std::vector<int>{1, 2, 1}));
}

TEST(ListViterbi, RestartsAfterAFrameWithoutLiveStates) {
  ListViterbiOptions o;
  o.k = 3;
  o.delay = 0;
  ListViterbi lv(o);
  lv.AddFrame({-1, -2}, Eigen::MatrixXf());
  lv.AddFrame({kNegInf}, Eigen::MatrixXf::Zero(2, 1));
  EXPECT_EQ(lv.CurrentState(), -1);
  EXPECT_TRUE(lv.Best(3).empty());
  lv.AddFrame({-3, -1}, Eigen::MatrixXf::Zero(1, 2));
  const auto best = lv.Best(3);
  ASSERT_EQ(best.size(), 2u);
  EXPECT_EQ(best[0].first_frame, 2);
  EXPECT_EQ(best[0].states, std::vector<int>{1});
  EXPECT_EQ(best[0].score, -1);
}

TEST(ListViterbi, RejectsBadInput) {
  EXPECT_THROW(ListViterbi(ListViterbiOptions{.k = 0}), std::invalid_argument);
  EXPECT_THROW(ListViterbi(ListViterbiOptions{.k = 5000}), std::invalid_argument);
  EXPECT_THROW(ListViterbi(ListViterbiOptions{.window = 5, .delay = 5}), std::invalid_argument);
  ListViterbi lv;
  EXPECT_THROW(lv.AddFrame({std::nan("")}, Eigen::MatrixXf()), std::invalid_argument);
  lv.AddFrame({0, 0}, Eigen::MatrixXf());
  EXPECT_THROW(lv.AddFrame({0}, Eigen::MatrixXf::Zero(3, 1)), std::invalid_argument);
  Eigen::MatrixXf m = Eigen::MatrixXf::Zero(2, 1);
  m(1, 0) = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(lv.AddFrame({0}, m), std::invalid_argument);
  EXPECT_EQ(lv.num_frames(), 1);
}

}  // namespace
}  // namespace mvpose::tracking
