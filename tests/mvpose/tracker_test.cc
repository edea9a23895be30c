#include "mvpose/tracker.h"

#include <algorithm>
#include <chrono>
#include <ctime>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <random>
#include <set>
#include <vector>

#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include "mvpose/sq/kinematics.h"
#include "mvpose/tracking/kalman.h"
#include "test_utils.h"

namespace mvpose {
namespace {

namespace pi = sq::pose_index;
constexpr double kNegInf = -std::numeric_limits<double>::infinity();

const sq::BodyShape& Shape() {
  static const sq::BodyShape shape = sq::BodyShape::Generic();
  return shape;
}

// A detection (source_view 0) with both emissions set to `emission`.
Hypothesis MakeState(const sq::UpperBodyPose& pose, double emission, std::uint64_t key, int source_view = 0) {
  Hypothesis h;
  h.pose = pose;
  h.key = key;
  h.source_view = source_view;
  h.log_likelihood = emission;
  h.log_render = emission;
  h.log_score = emission;
  FillLocations(Shape(), &h);
  return h;
}

// d_x (T0), metres.
double MeanLocationDistance(const Hypothesis& a, const Hypothesis& b) {
  double d = 0;
  for (int k = 0; k < sq::kNumLocations; ++k) d += (a.locations[k] - b.locations[k]).norm();
  return d / sq::kNumLocations;
}

// A person walking along +x at 3 cm per frame (1.2 m/s at 20 Hz) while
// bending both elbows slowly.
sq::UpperBodyPose TruePose(int f) {
  sq::UpperBodyPose p = sq::UpperBodyPose::Canonical(Eigen::Vector3d(0.03 * f, 0, 1.1));
  p[pi::kLeftShoulderTheta] = 0.9;
  p[pi::kRightShoulderTheta] = 1.1;
  p[pi::kLeftElbow] = 0.4 + 0.02 * f;
  p[pi::kRightElbow] = 0.6 + 0.01 * f;
  return p;
}

// A pose far from `truth`: root 0.3-0.6 m away horizontally, turned and
// with other arm angles.
sq::UpperBodyPose Distractor(const sq::UpperBodyPose& truth, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  sq::UpperBodyPose p = truth;
  const double r = 0.3 + 0.3 * u(rng), a = 2 * std::numbers::pi * u(rng);
  p.set_position(truth.position() + Eigen::Vector3d(r * std::cos(a), r * std::sin(a), 0));
  p[pi::kTorsoPsi] = 2 * std::numbers::pi * u(rng);
  for (int i : {pi::kLeftShoulderPhi, pi::kLeftShoulderTheta, pi::kRightShoulderPhi, pi::kRightShoulderTheta,
                pi::kLeftElbow, pi::kRightElbow})
    p[i] += 1.0 * (u(rng) - 0.5);
  return p;
}

// The ghost: the true motion 45 cm to the side, turned around.
sq::UpperBodyPose Ghost(int f) {
  sq::UpperBodyPose p = TruePose(f);
  p.set_position(p.position() + Eigen::Vector3d(0, 0.45, 0));
  p[pi::kTorsoPsi] += std::numbers::pi;
  return p;
}

constexpr std::uint64_t kTruthKey = 1, kGhostKey = 2, kDistractorKey = 100;

// Frames 0..n-1: the truth (emission 0), 20 distractors (emission in
// [-6, -2]) and in frames ghost_first..ghost_last the ghost with emission
// `ghost_emission`.
std::vector<std::vector<Hypothesis>> GhostSequence(int n, int ghost_first, int ghost_last, double ghost_emission,
                                                   std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> e(-6, -2);
  std::vector<std::vector<Hypothesis>> frames(n);
  for (int f = 0; f < n; ++f) {
    for (int d = 0; d < 20; ++d)
      frames[f].push_back(MakeState(Distractor(TruePose(f), rng), e(rng), kDistractorKey + d));
    if (f >= ghost_first && f <= ghost_last) frames[f].push_back(MakeState(Ghost(f), ghost_emission, kGhostKey));
    frames[f].push_back(MakeState(TruePose(f), 0.0, kTruthKey));
  }
  return frames;
}

std::uint64_t ArgmaxKey(const std::vector<Hypothesis>& states) {
  const Hypothesis* best = &states[0];
  for (const Hypothesis& h : states)
    if (h.log_likelihood > best->log_likelihood) best = &h;
  return best->key;
}

// λ-weighted log transitions around the ghost frames g0..g1: into the
// ghost (g0-1 -> g0), along it (g0 -> g1), back (g1 -> g1+1), and along the
// truth from g0-1 to g1 and to g1+1.
struct GhostCosts {
  double in = 0, along = 0, out = 0, truth_to_g1 = 0, truth_to_after = 0;
};
// The transition is the tracker's: (T4) plus the weighted walking-direction
// term.
GhostCosts Costs(int g0, int g1, double lambda, double heading_weight = TrackerOptions{}.heading_weight) {
  const auto& m = tracking::DefaultTransitionModel();
  auto t = [&](const sq::UpperBodyPose& a, const sq::UpperBodyPose& b) {
    const auto la = sq::PoseBody(Shape(), a).locations, lb = sq::PoseBody(Shape(), b).locations;
    return lambda * (m.LogTransition(la, lb) + heading_weight * m.LogHeading(la, lb));
  };
  GhostCosts c;
  c.in = t(TruePose(g0 - 1), Ghost(g0));
  for (int f = g0; f < g1; ++f) c.along += t(Ghost(f), Ghost(f + 1));
  c.out = t(Ghost(g1), TruePose(g1 + 1));
  for (int f = g0 - 1; f < g1; ++f) c.truth_to_g1 += t(TruePose(f), TruePose(f + 1));
  c.truth_to_after = c.truth_to_g1 + t(TruePose(g1), TruePose(g1 + 1));
  return c;
}

TEST(Tracker, RankOneTrajectoryFollowsTheTruthWhereThePerFrameArgmaxJumps) {
  const int n = 40, g0 = 15, g1 = 18;
  const double ghost_emission = 3.0;  // better than the truth (0) in 4 frames
  const auto frames = GhostSequence(n, g0, g1, ghost_emission, testing::TestSeed());
  for (int f = g0; f <= g1; ++f) ASSERT_EQ(ArgmaxKey(frames[f]), kGhostKey) << f;
  for (int f = 0; f < g0; ++f) ASSERT_EQ(ArgmaxKey(frames[f]), kTruthKey) << f;

  // The setup is decisive under the default model: leaving the truth for
  // the ghost at any of its frames costs more than 4 frames of advantage.
  TrackerOptions options;
  const GhostCosts c = Costs(g0, g1, options.lambda);
  ASSERT_LT(4 * ghost_emission + c.in + c.along - c.truth_to_g1, -3.0);

  SequenceTracker tracker(Shape(), options);
  for (int f = 0; f < n; ++f) {
    const TrackerOutput out = tracker.AddFrame(f, frames[f]);
    ASSERT_TRUE(out.has_pose);
    EXPECT_EQ(out.frame, f);
    EXPECT_EQ(out.current.key, kTruthKey) << "frame " << f;
    EXPECT_EQ(out.current.pose.vector(), TruePose(f).vector());
    // ranked: each state once, best first, starting with `current`.
    ASSERT_FALSE(out.ranked.empty());
    EXPECT_EQ(out.ranked[0].key, out.current.key);
    EXPECT_EQ(out.ranked[0].log_score, out.current.log_score);
    std::set<std::uint64_t> keys;
    for (std::size_t r = 0; r < out.ranked.size(); ++r) {
      EXPECT_TRUE(keys.insert(out.ranked[r].key).second) << "state listed twice at rank " << r;
      if (r > 0) {
        EXPECT_LE(out.ranked[r].log_score, out.ranked[r - 1].log_score);
      }
    }
    EXPECT_LE(out.ranked.size(), frames[f].size());
  }
  EXPECT_EQ(tracker.frames(), n);

  // Control: without the motion prior the tracker is the per-frame argmax.
  options.lambda = 0;
  SequenceTracker no_prior(Shape(), options);
  for (int f = 0; f < n; ++f)
    EXPECT_EQ(no_prior.AddFrame(f, frames[f]).current.key, ArgmaxKey(frames[f])) << "frame " << f;
}

TEST(Tracker, DelayedDecisionEqualsTheFinalBacktrackedPath) {
  const int n = 40, g0 = 15, g1 = 18;
  TrackerOptions options;
  options.delay = 10;
  // Ghost advantage a (per frame) between the two thresholds: the path
  // ending in the ghost at its last frame beats the truth (immediate output
  // jumps), but the full path that must come back loses (final decision
  // stays on the truth).
  const GhostCosts c = Costs(g0, g1, options.lambda);
  const double lo = (c.truth_to_g1 - c.in - c.along) / 4;
  const double hi = (c.truth_to_after - c.in - c.along - c.out) / 4;
  ASSERT_LT(lo + 0.5, hi);
  const double a = 0.5 * (lo + hi);
  const auto frames = GhostSequence(n, g0, g1, a, testing::TestSeed(7));

  SequenceTracker tracker(Shape(), options);
  std::vector<std::pair<int, Hypothesis>> delayed;
  for (int f = 0; f < n; ++f) {
    const TrackerOutput out = tracker.AddFrame(f, frames[f]);
    ASSERT_TRUE(out.has_pose);
    if (f == g1) {
      EXPECT_EQ(out.current.key, kGhostKey) << "the immediate output should jump at frame " << f;
    }
    if (f > g1 + 2 || f < g0) {  // (just after the ghost a distractor near it may end the best path)
      EXPECT_EQ(out.current.key, kTruthKey) << "frame " << f;
    }
    if (f < options.delay) {
      EXPECT_FALSE(out.delayed.has_value()) << f;
    } else {
      ASSERT_TRUE(out.delayed.has_value()) << f;
      EXPECT_EQ(out.delayed->first, f - options.delay);
      delayed.push_back(*out.delayed);
    }
  }
  const auto path = tracker.BestPath();
  ASSERT_EQ(static_cast<int>(path.size()), n);  // window 50 > 40 frames
  for (int f = 0; f < n; ++f) {
    EXPECT_EQ(path[f].first, f);
    EXPECT_EQ(path[f].second.key, kTruthKey) << "final path at frame " << f;
  }
  ASSERT_EQ(static_cast<int>(delayed.size()), n - options.delay);
  for (const auto& [f, h] : delayed) {
    EXPECT_EQ(h.key, path[f].second.key) << "delayed decision for frame " << f;
    EXPECT_EQ(h.pose.vector(), path[f].second.pose.vector()) << f;
  }
}

// A stretch of frames in which no detection is near the truth: the
// predictions, verified by a simulated rendering likelihood, bridge it.
struct BridgeResult {
  std::vector<double> gap_error;  // d_x of the output in the gap frames
  std::vector<bool> gap_is_prediction;
  double max_after = 0;           // d_x after the gap (from frame gap_end + 2)
  std::size_t min_distinct = 1000000;
};
// Kalman settings for a smooth walk: jerk 2 mm/frame^3 and 1 cm position
// noise. (With the libtracking defaults, 1 cm/frame^3 and 2 cm, the
// predicted std is ~4 cm per axis; the sampled noise then feeds back
// through the filter and the 60 predictions here drift off within ~8 gap
// frames.)
tracking::KalmanOptions BridgeKalman() {
  tracking::KalmanOptions k;
  k.jerk_sigma = 0.002;
  k.measurement_sigma = 0.01;
  return k;
}

BridgeResult RunBridge(int predictions, std::uint32_t seed) {
  const int n = 40, gap0 = 20, gap1 = 29;
  TrackerOptions options;
  options.trajectories = 100;
  options.predictions = predictions;
  options.seed = seed;
  options.prediction.kalman = BridgeKalman();
  SequenceTracker tracker(Shape(), options);
  std::mt19937 rng(seed);
  const double sigma_v = 0.01;  // the simulated verifier: log L = -d_x^2 / (2 sigma_v^2)
  std::vector<sq::UpperBodyPose> pending;
  BridgeResult r;
  for (int f = 0; f < n; ++f) {
    const Hypothesis truth = MakeState(TruePose(f), 0.0, kTruthKey);
    std::vector<Hypothesis> det, pred;
    for (int d = 0; d < 10; ++d) det.push_back(MakeState(Distractor(TruePose(f), rng), -4.0, kDistractorKey + d));
    if (f < gap0 || f > gap1) det.insert(det.begin(), truth);
    for (std::size_t p = 0; p < pending.size(); ++p) {
      Hypothesis h = MakeState(pending[p], 0.0, 1000 + p, -1);
      const double d = MeanLocationDistance(h, truth);
      h.log_likelihood = h.log_render = -0.5 * (d / sigma_v) * (d / sigma_v);
      pred.push_back(h);
    }
    const TrackerOutput out = tracker.AddFrame(f, det, pred);
    EXPECT_TRUE(out.has_pose);
    const double err = MeanLocationDistance(out.current, truth);
    if (f >= gap0 && f <= gap1) {
      r.gap_error.push_back(err);
      r.gap_is_prediction.push_back(out.current.source_view == -1);
    }
    if (f >= gap1 + 2) r.max_after = std::max(r.max_after, err);
    pending = tracker.Predict();
    EXPECT_EQ(static_cast<int>(pending.size()), predictions);
    if (predictions > 0) r.min_distinct = std::min(r.min_distinct, tracker.distinct_trajectories_drawn());
  }
  return r;
}

TEST(Tracker, PredictionsBridgeFramesWithoutAGoodDetection) {
  const std::uint32_t seed = testing::TestSeed(3);
  // Bounds from the Kalman settings: sigma_p, the per-axis std of the
  // predicted position after a long track. A sampled location lies within
  // 2 sqrt(3) sigma_p of the Kalman mean with probability 0.99 (chi
  // distribution, 3 dof) and within 3 sqrt(3) sigma_p with probability
  // 1 - 1e-5; the emission picks samples near the truth, but the chosen
  // states also feed the next filter, so the mean drifts (the motion prior
  // favours slower motion than the 3 cm/frame walk). Bounds: every gap
  // frame within 3 sqrt(3) sigma_p, the mean over the gap within
  // 2 sqrt(3) sigma_p (seen over 20 seeds: means 1.6-3.0 cm, maxima <= 4.8
  // cm, against 5.2 / 7.7 cm here).
  tracking::ConstantAccelerationKalman kf(BridgeKalman());
  std::vector<Eigen::Vector3d> track;
  for (int f = 0; f < 30; ++f) track.push_back(Eigen::Vector3d(0.03 * f, 0, 1.1));
  kf.Filter(track);
  double var = 0;
  kf.Predict(&var);
  const double bound = 3 * std::sqrt(3.0) * std::sqrt(var), mean_bound = 2 * std::sqrt(3.0) * std::sqrt(var);
  ASSERT_LT(bound, 0.1);  // well below the distractors (> 0.2 m away)

  const BridgeResult with = RunBridge(60, seed);
  double mean = 0;
  for (std::size_t i = 0; i < with.gap_error.size(); ++i) {
    EXPECT_TRUE(with.gap_is_prediction[i]) << "gap frame " << i;
    EXPECT_LT(with.gap_error[i], bound) << "gap frame " << i;
    mean += with.gap_error[i] / with.gap_error.size();
  }
  EXPECT_LT(mean, mean_bound);
  EXPECT_LT(with.max_after, 1e-9);  // back on the true detections
  std::printf("bridge: sigma_p %.2f cm, bounds %.2f cm (mean) / %.2f cm (each), gap error mean %.2f cm, max %.2f "
              "cm; >= %zu distinct trajectories drawn per frame\n",
              100 * std::sqrt(var), 100 * mean_bound, 100 * bound, 100 * mean,
              100 * *std::max_element(with.gap_error.begin(), with.gap_error.end()), with.min_distinct);

  // Control: without predictions the gap frames get distractors.
  const BridgeResult without = RunBridge(0, seed);
  for (std::size_t i = 0; i < without.gap_error.size(); ++i) EXPECT_GT(without.gap_error[i], 0.2) << i;
}

TEST(Tracker, EmptyFramesAndResetRestartTheTrellis) {
  TrackerOptions options;
  options.predictions = 5;
  SequenceTracker tracker(Shape(), options);
  EXPECT_TRUE(tracker.Predict().empty());
  EXPECT_TRUE(tracker.BestPath().empty());
  EXPECT_EQ(tracker.frames(), 0);
  EXPECT_EQ(tracker.last_frame(), -1);

  // Frame f: the truth (emission 0) and a far state with a slightly better
  // emission; after a trajectory on the truth the far one is too expensive,
  // at a fresh start (uniform prior) it wins.
  std::mt19937 rng(testing::TestSeed(11));
  auto frame = [&](int f) {
    return std::vector<Hypothesis>{MakeState(TruePose(f), 0.0, kTruthKey),
                                   MakeState(Distractor(TruePose(f), rng), 1.0, kDistractorKey)};
  };
  for (int f = 0; f < 5; ++f) {
    const std::vector<Hypothesis> truth_only{MakeState(TruePose(f), 0.0, kTruthKey)};
    EXPECT_EQ(tracker.AddFrame(f, truth_only).current.key, kTruthKey);
  }
  EXPECT_EQ(tracker.frames(), 5);
  EXPECT_EQ(tracker.AddFrame(5, frame(5)).current.key, kTruthKey);  // the control

  const TrackerOutput empty = tracker.AddFrame(6, std::vector<Hypothesis>{});
  EXPECT_FALSE(empty.has_pose);
  EXPECT_TRUE(empty.ranked.empty());
  EXPECT_FALSE(empty.delayed.has_value());
  EXPECT_EQ(tracker.frames(), 0);
  EXPECT_TRUE(tracker.Predict().empty());
  EXPECT_EQ(tracker.distinct_trajectories_drawn(), 0u);
  EXPECT_TRUE(tracker.BestPath().empty());
  const TrackerOutput fresh = tracker.AddFrame(7, frame(7));
  EXPECT_EQ(fresh.current.key, kDistractorKey);
  EXPECT_EQ(fresh.current.log_score, 1.0);  // J = the emission at a start
  EXPECT_EQ(tracker.frames(), 1);
  EXPECT_EQ(tracker.BestPath().size(), 1u);
  EXPECT_EQ(tracker.Predict().size(), 5u);
  EXPECT_GE(tracker.distinct_trajectories_drawn(), 1u);

  // A frame whose states are all impossible also restarts.
  std::vector<Hypothesis> impossible = frame(8);
  for (Hypothesis& h : impossible) h.log_likelihood = h.log_render = kNegInf;  // either emission
  EXPECT_FALSE(tracker.AddFrame(8, impossible).has_pose);
  EXPECT_EQ(tracker.frames(), 0);

  // A gap in the frame numbers restarts; frames must increase.
  for (int f = 9; f < 12; ++f) tracker.AddFrame(f, frame(f));
  EXPECT_EQ(tracker.frames(), 3);
  EXPECT_EQ(tracker.AddFrame(14, frame(14)).current.key, kDistractorKey);
  EXPECT_EQ(tracker.frames(), 1);
  EXPECT_THROW(tracker.AddFrame(14, frame(14)), std::invalid_argument);
  EXPECT_THROW(tracker.AddFrame(3, frame(3)), std::invalid_argument);

  tracker.Reset();
  EXPECT_EQ(tracker.frames(), 0);
  EXPECT_EQ(tracker.last_frame(), -1);
  EXPECT_TRUE(tracker.Predict().empty());
  const TrackerOutput again = tracker.AddFrame(0, frame(0));  // any frame number after Reset()
  EXPECT_TRUE(again.has_pose);
  EXPECT_EQ(again.current.key, kDistractorKey);
}

TEST(Tracker, DetectionsAreTruncatedPredictionsKeptAndLocationsFilled) {
  TrackerOptions options;
  options.states_per_frame = 3;
  SequenceTracker tracker(Shape(), options);
  std::vector<Hypothesis> states;
  for (int d = 0; d < 5; ++d) states.push_back(MakeState(TruePose(0), -d, 10 + d, 0));
  states[4].log_likelihood = states[4].log_render = 5;  // the best emission, but 5th in the caller's ranking: dropped
  for (int p = 0; p < 2; ++p) {
    Hypothesis h = MakeState(TruePose(0), -10 - p, 20 + p, -1);
    for (Eigen::Vector3d& l : h.locations) l.setZero();  // not filled: the tracker fills them
    states.push_back(h);
  }
  // Interleave a prediction between detections: the split keeps the order.
  std::swap(states[1], states[5]);
  const TrackerOutput out = tracker.AddFrame(0, states);
  std::set<std::uint64_t> keys;
  for (const Hypothesis& h : out.ranked) keys.insert(h.key);
  EXPECT_EQ(keys, (std::set<std::uint64_t>{10, 12, 13, 20, 21}));  // the first 3 detections, both predictions
  EXPECT_EQ(out.current.key, 10u);
  for (const Hypothesis& h : out.ranked)
    if (h.key >= 20) {
      const auto expected = sq::PoseBody(Shape(), h.pose).locations;
      for (int k = 0; k < sq::kNumLocations; ++k) EXPECT_EQ(h.locations[k], expected[k]);
    }
  // The two-list form: detections truncated, predictions all kept.
  SequenceTracker two(Shape(), options);
  std::vector<Hypothesis> det, pred;
  for (int d = 0; d < 5; ++d) det.push_back(MakeState(TruePose(0), -d, 10 + d, 0));
  for (int p = 0; p < 4; ++p) pred.push_back(MakeState(TruePose(0), -10 - p, 20 + p, 0));
  EXPECT_EQ(two.AddFrame(0, det, pred).ranked.size(), 7u);
}

TEST(Tracker, WalkingDirectionSeparatesAStateFromItsTurnedTwin) {
  // Walking along +x at 5 cm per frame; in every frame the truth and its
  // twin turned by 180 degrees in place have the same emission, and (T4)
  // sees the same displacements on both paths.
  auto pose = [](int f, bool turned) {
    sq::UpperBodyPose p = TruePose(0);
    p.set_position(Eigen::Vector3d(0.05 * f, 0, 1.1));
    if (turned) p[pi::kTorsoPsi] += std::numbers::pi;
    return p;
  };
  const auto& model = tracking::DefaultTransitionModel();
  ASSERT_TRUE(model.has_heading());
  const auto walk = [&](double heading_weight) {
    TrackerOptions options;
    options.heading_weight = heading_weight;
    options.predictions = 0;
    SequenceTracker tracker(Shape(), options);
    TrackerOutput out;
    for (int f = 0; f < 12; ++f)
      out = tracker.AddFrame(f, {MakeState(pose(f, true), -1.0, kGhostKey), MakeState(pose(f, false), -1.0, kTruthKey)});
    return out;
  };
  const TrackerOutput with = walk(1.0);
  EXPECT_EQ(with.current.key, kTruthKey);
  ASSERT_GE(with.ranked.size(), 2u);
  // The twin's best trajectory is at least the all-twin one: 11 transitions
  // walking backwards, each lambda * (log p(forward) - log p(backward))
  // worse than the truth's.
  const auto la = sq::PoseBody(Shape(), pose(0, false)).locations, lb = sq::PoseBody(Shape(), pose(1, false)).locations;
  const auto ta = sq::PoseBody(Shape(), pose(0, true)).locations, tb = sq::PoseBody(Shape(), pose(1, true)).locations;
  const double per_frame = model.LogHeading(la, lb) - model.LogHeading(ta, tb);
  EXPECT_GT(per_frame, 0.5);
  const double gap = with.ranked[0].log_score - with.ranked[1].log_score;
  EXPECT_GT(gap, 0.1);
  EXPECT_LE(gap, 11 * TrackerOptions{}.lambda * per_frame + 1e-3);
  // Without the term the two are tied: only the heading decided.
  const TrackerOutput without = walk(0.0);
  ASSERT_GE(without.ranked.size(), 2u);
  EXPECT_NEAR(without.ranked[0].log_score, without.ranked[1].log_score, 1e-9);
}

TEST(Tracker, FacingTheMotionSeparatesAStateFromItsTurnedTwinOnceTheTorsoHasMoved) {
  // As above, walking along +x at 5 cm per frame; the term looks at the
  // best trajectory's torso motion over facing_frames frames.
  auto pose = [](int f, bool turned, double speed) {
    sq::UpperBodyPose p = TruePose(0);
    p.set_position(Eigen::Vector3d(speed * f, 0, 1.1));
    if (turned) p[pi::kTorsoPsi] += std::numbers::pi;
    return p;
  };
  const auto& model = tracking::DefaultTransitionModel();
  ASSERT_TRUE(model.has_heading());
  const auto walk = [&](double facing_weight, int frames, double speed) {
    TrackerOptions options;
    options.facing_weight = facing_weight;
    options.facing_frames = 10;
    options.predictions = 0;
    SequenceTracker tracker(Shape(), options);
    TrackerOutput out;
    for (int f = 0; f < frames; ++f)
      out = tracker.AddFrame(
          f, {MakeState(pose(f, true, speed), -1.0, kGhostKey), MakeState(pose(f, false, speed), -1.0, kTruthKey)});
    return out;
  };
  // Frames 10 and 11 follow 10 frames of motion: each adds
  // log p(alpha_truth | 5 cm) - log p(alpha_twin | 5 cm) to the gap.
  const TrackerOutput with = walk(1.0, 12, 0.05);
  EXPECT_EQ(with.current.key, kTruthKey);
  ASSERT_GE(with.ranked.size(), 2u);
  auto alpha = [&](bool turned) {
    tracking::LocationArray now = sq::PoseBody(Shape(), pose(11, turned, 0.05)).locations;
    tracking::LocationArray back = now;
    back[0] -= Eigen::Vector3d(0.45, 0, 0);  // 9 frame steps
    return tracking::TransitionModel::HeadingAngle(back, now);
  };
  const double per_frame = model.LogHeading(alpha(false), 5.0) - model.LogHeading(alpha(true), 5.0);
  EXPECT_GT(per_frame, 0.5);
  const double gap = with.ranked[0].log_score - with.ranked[1].log_score;
  EXPECT_GT(gap, 0.1);
  EXPECT_LE(gap, 2 * per_frame + 1e-6);
  // The motion the term used: the best trajectory's torso over 9 steps.
  {
    TrackerOptions options;
    options.predictions = 0;
    SequenceTracker tracker(Shape(), options);
    for (int f = 0; f < 12; ++f) tracker.AddFrame(f, {MakeState(pose(f, false, 0.05), -1.0, kTruthKey)});
    const std::optional<Eigen::Vector3d> m = tracker.BestMotion(9);
    ASSERT_TRUE(m.has_value());
    EXPECT_NEAR((*m - Eigen::Vector3d(0.45, 0, 0)).norm(), 0.0, 1e-9);
    EXPECT_FALSE(tracker.BestMotion(12).has_value());  // the trajectory holds 12 frames: 11 steps
    EXPECT_TRUE(tracker.BestMotion(11).has_value());
  }
  // Not before the baseline is there, not when standing, not when off.
  for (const TrackerOutput& tied : {walk(1.0, 10, 0.05), walk(1.0, 12, 0.0), walk(0.0, 12, 0.05)}) {
    ASSERT_GE(tied.ranked.size(), 2u);
    EXPECT_NEAR(tied.ranked[0].log_score, tied.ranked[1].log_score, 1e-9);
  }
}

TEST(Tracker, RenderCuesEnterTheEmission) {
  std::vector<Hypothesis> s{MakeState(TruePose(0), -1, 1), MakeState(TruePose(0), -1.5, 2)};
  s[1].log_cues = 1.0;  // e.g. the texture cue
  for (auto emission : {TrackerOptions::Emission::kLikelihood, TrackerOptions::Emission::kProbability}) {
    TrackerOptions options;
    options.emission = emission;
    SequenceTracker tracker(Shape(), options);
    const TrackerOutput out = tracker.AddFrame(0, s);
    EXPECT_EQ(out.current.key, 2u);
    EXPECT_DOUBLE_EQ(out.current.log_score, -0.5);
  }
}

TEST(Tracker, EmissionIsTheLikelihoodOrTheProbability) {
  auto states = [] {
    std::vector<Hypothesis> s{MakeState(TruePose(0), 0, 1), MakeState(TruePose(0), 0, 2)};
    s[0].log_likelihood = -1;
    s[0].log_render = -3;
    s[1].log_likelihood = -2;
    s[1].log_render = -0.5;
    return s;
  };
  TrackerOptions options;
  EXPECT_EQ(options.emission, TrackerOptions::Emission::kProbability);  // the default
  options.emission = TrackerOptions::Emission::kLikelihood;
  SequenceTracker likelihood(Shape(), options);
  const TrackerOutput a = likelihood.AddFrame(0, states());
  EXPECT_EQ(a.current.key, 1u);
  EXPECT_EQ(a.current.log_score, -1);
  options.emission = TrackerOptions::Emission::kProbability;
  SequenceTracker probability(Shape(), options);
  const TrackerOutput b = probability.AddFrame(0, states());
  EXPECT_EQ(b.current.key, 2u);
  EXPECT_EQ(b.current.log_score, -0.5);
}

TEST(Tracker, RejectsInvalidOptionsAndInput) {
  EXPECT_TRUE(TrackerOptions{}.IsValid());
  auto invalid = [](auto change, const char* field) {
    TrackerOptions o;
    change(o);
    std::string why;
    EXPECT_FALSE(o.IsValid(&why)) << field;
    EXPECT_NE(why.find(field), std::string::npos) << why;
    EXPECT_THROW(SequenceTracker(Shape(), o), std::invalid_argument) << field;
  };
  invalid([](TrackerOptions& o) { o.trajectories = 0; }, "trajectories");
  invalid([](TrackerOptions& o) { o.trajectories = 5000; }, "trajectories");
  invalid([](TrackerOptions& o) { o.window = 0; }, "window");
  invalid([](TrackerOptions& o) { o.lambda = -0.1; }, "lambda");
  invalid([](TrackerOptions& o) { o.lambda = std::numeric_limits<double>::quiet_NaN(); }, "lambda");
  invalid([](TrackerOptions& o) { o.delay = -1; }, "delay");
  invalid([](TrackerOptions& o) { o.delay = o.window; }, "delay");
  invalid([](TrackerOptions& o) { o.states_per_frame = 0; }, "states_per_frame");
  invalid([](TrackerOptions& o) { o.predictions = -1; }, "predictions");
  invalid([](TrackerOptions& o) { o.heading_weight = -1; }, "heading_weight");
  invalid([](TrackerOptions& o) { o.prediction.kalman.jerk_sigma = -1; }, "jerk_sigma");
  invalid([](TrackerOptions& o) { o.emission = static_cast<TrackerOptions::Emission>(7); }, "emission");
  EXPECT_THROW(SequenceTracker(Shape(), TrackerOptions{}, tracking::TransitionModel{}), std::invalid_argument);

  SequenceTracker tracker(Shape());
  std::vector<Hypothesis> s{MakeState(TruePose(0), 0, 1), MakeState(TruePose(0), 0, 2)};
  auto message = [&](std::vector<Hypothesis> states) {
    try {
      tracker.AddFrame(0, std::move(states));
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no exception");
  };
  auto nan = s;
  nan[1].log_likelihood = nan[1].log_render = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NE(message(nan).find("state 1"), std::string::npos) << message(nan);
  auto inf = s;
  inf[0].log_likelihood = inf[0].log_render = std::numeric_limits<double>::infinity();
  EXPECT_NE(message(inf).find("state 0"), std::string::npos) << message(inf);
  auto bad = s;
  bad[1].locations[3].x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NE(message(bad).find("non-finite locations"), std::string::npos) << message(bad);
  EXPECT_EQ(tracker.last_frame(), -1);  // nothing was added
  EXPECT_TRUE(tracker.AddFrame(0, s).has_pose);
}

// CPU time of the calling thread (s): with one TBB thread all the work runs
// on it, so this is the one-core cost even on a loaded machine.
double ThreadSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// The reference's per-frame size: 800 detections + 400 predictions, K =
// 500, on one core. Reports the time per AddFrame (transition table and
// List Viterbi step) and of one Predict().
TEST(Tracker, TimesAFrameOf1200StatesOnOneCore) {
  tbb::global_control one_core(tbb::global_control::max_allowed_parallelism, 1);
  std::mt19937 rng(testing::TestSeed(13));
  std::normal_distribution<double> n01(0, 1);
  auto frame = [&](int f) {
    std::vector<Hypothesis> s;
    for (int j = 0; j < 1200; ++j) {
      sq::UpperBodyPose p = TruePose(f);
      p.set_position(p.position() + 0.03 * Eigen::Vector3d(n01(rng), n01(rng), 0.3 * n01(rng)));
      for (int i = pi::kTorsoPhi; i < sq::kUpperBodyPoseDim; ++i)
        if (i != pi::kHeadTheta) p[i] += 0.1 * n01(rng);
      s.push_back(MakeState(p, -std::abs(n01(rng)) * 5, j, j < 800 ? 0 : -1));
    }
    return s;
  };
  TrackerOptions options;
  SequenceTracker tracker(Shape(), options);
  const int frames = 8, warmup = 3;
  double wall = 0, cpu = 0;
  std::size_t ranked = 0;
  std::vector<tracking::LocationArray> prev_locations, locations;
  for (int f = 0; f < frames; ++f) {
    std::vector<Hypothesis> states = frame(f);
    prev_locations = std::move(locations);
    locations.clear();
    for (const Hypothesis& h : states) locations.push_back(h.locations);
    const auto t0 = std::chrono::steady_clock::now();
    const double c0 = ThreadSeconds();
    const TrackerOutput out = tracker.AddFrame(f, std::move(states));
    if (f >= warmup) {
      cpu += ThreadSeconds() - c0;
      wall += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }
    ASSERT_TRUE(out.has_pose);
    ranked = out.ranked.size();
  }
  EXPECT_GT(ranked, 1u);
  EXPECT_LE(ranked, 500u);
  // The share of the transition table (T4) alone.
  const double c_matrix = ThreadSeconds();
  const Eigen::MatrixXf table = tracking::DefaultTransitionModel().LogTransitionMatrix(prev_locations, locations);
  const double matrix_s = ThreadSeconds() - c_matrix;
  EXPECT_EQ(table.rows(), 1200);
  const auto t0 = std::chrono::steady_clock::now();
  const double c0 = ThreadSeconds();
  const auto predictions = tracker.Predict();
  const double predict_cpu = ThreadSeconds() - c0;
  const double predict_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(predictions.size(), 400u);
  const double per_frame_ms = 1000 * cpu / (frames - warmup);
  std::printf(
      "AddFrame (1200 states, K 500, 1 core): %.1f ms CPU (%.1f ms wall), of which the transition table %.1f ms; "
      "Predict (400): %.1f ms CPU (%.1f ms wall), %zu distinct trajectories\n",
      per_frame_ms, 1000 * wall / (frames - warmup), 1000 * matrix_s, 1000 * predict_cpu, 1000 * predict_s,
      tracker.distinct_trajectories_drawn());
  ::testing::Test::RecordProperty("add_frame_ms", std::to_string(per_frame_ms));
  ::testing::Test::RecordProperty("predict_ms", std::to_string(1000 * predict_cpu));
}

}  // namespace
}  // namespace mvpose
