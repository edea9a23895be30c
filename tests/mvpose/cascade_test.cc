// The verification cascade on exact synthetic geometry: a clean synthetic
// scene (no clutter, the generic body, true masks) and the tiny tree.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>
#include <map>
#include <memory>
#include <fstream>
#include <random>
#include <sstream>

#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>

#include "../test_utils.h"
#include "tiny_fixture.h"
#include "mvpose/cascade.h"
#include "mvpose/dataset.h"
#include "mvpose/exemplar/exemplar_renderer.h"
#include "mvpose/exemplar/tree_builder.h"
#include "mvpose/experiment.h"
#include "mvpose/optimisation_experiment.h"
#include "mvpose/pipeline.h"
#include "mvpose/sq/metrics.h"
#include "mvpose/synth.h"
#include "mvpose/training.h"
#include "mvpose/tracking/inverse_kinematics.h"

namespace mvpose {
namespace {

using testfx::Clean;
using testfx::FastConfig;
using testfx::Fixture;


struct PreparedFrame {
  std::unique_ptr<Recogniser> rec;
  FramePreprocessing pre;
  PersonFrame frame;
  sq::UpperBodyPose truth;
};

// Frame f of the clean scene with the true masks, its one person.
PreparedFrame Prepare(int f) {
  const Fixture& fx = Clean();
  PreparedFrame p;
  p.rec = std::make_unique<Recogniser>(*fx.model, fx.dataset->calibration(), PipelineConfig{});
  std::vector<cv::Mat> masks;
  for (int c = 0; c < fx.dataset->NumCameras(); ++c) masks.push_back(fx.dataset->LoadMask(c, f));
  p.pre = p.rec->PreprocessWithMasks(f, fx.dataset->LoadFrame(f), masks);
  EXPECT_EQ(p.pre.blobs.size(), 1u);
  if (p.pre.blobs.empty()) return p;
  p.frame = p.rec->MakePersonFrame(f, p.rec->MakeViews(p.pre.blobs[0]), p.pre.blobs[0]);
  const PersonRecord* t = NearestTruth(fx.truth.at(static_cast<std::size_t>(f)), p.pre.blobs[0].foot_point);
  EXPECT_NE(t, nullptr);
  if (t) p.truth = sq::UpperBodyPose(t->full_pose.vector().head<sq::kUpperBodyPoseDim>());
  return p;
}

// The hypothesis the generator would make for the true pose in view v:
// the truth's snapped key in that view's exemplar frame at the projected
// torso centre.
Hypothesis TrueHypothesis(const PersonFrame& frame, int v, const sq::UpperBodyPose& truth) {
  const PersonView& view = frame.views[static_cast<std::size_t>(v)];
  Hypothesis h;
  h.source_view = v;
  const Eigen::Vector3d ray = (truth.position() - view.camera->center()).normalized();
  h.key = frame.pose_space->Snap(exemplar::WorldPoseToExemplar(truth, ray));
  EXPECT_TRUE(view.ProjectScaled(truth.position(), &h.source_pixel));
  h.leaf = *frame.tree->FindLeaf(h.key);
  h.pose = exemplar::ExemplarPoseToWorld(frame.pose_space->PoseOf(h.key), ray, truth.position());
  return h;
}

TEST(Cascade, ExemplarVerificationTriangulatesTheTrueHypothesis) {
  const Fixture& fx = Clean();
  for (int f : {0, 3}) {
    PreparedFrame p = Prepare(f);
    ASSERT_GE(p.frame.views.size(), 2u);
    for (int v = 0; v < static_cast<int>(p.frame.views.size()); ++v) {
      std::vector<Hypothesis> hyps{TrueHypothesis(p.frame, v, p.truth)};
      const sq::UpperBodyPose snapped = hyps[0].pose;
      ExemplarVerifier verifier(ExemplarVerifierOptions{});
      verifier.Verify(p.frame, &hyps);
      ASSERT_EQ(hyps.size(), 1u) << "frame " << f << " view " << v << ": the true hypothesis was rejected";
      // The search visits every pixel of the epipolar segments: the
      // triangulated torso centre is within a few scaled pixels (1/60 m
      // each) of the truth, limited by the pose grid of the tiny tree.
      const double position_error = (hyps[0].pose.position() - p.truth.position()).norm();
      EXPECT_LT(position_error, 0.10) << "frame " << f << " view " << v;
      // The pose itself is the snapped one, re-embedded at the position.
      sq::UpperBodyPose aligned = hyps[0].pose;
      aligned.set_position(snapped.position());
      EXPECT_LT(sq::PoseDistance(sq::PoseBody(fx.shape, aligned), sq::PoseBody(fx.shape, snapped)), 0.03)
          << "frame " << f << " view " << v;
    }
  }
}

// Candidates that share (view, leaf, segment) share one epipolar search;
// each keeps the result it gets when verified on its own.
TEST(Cascade, ExemplarVerificationDoesEachDistinctSearchOnceWithTheSameResult) {
  PreparedFrame p = Prepare(0);
  ASSERT_GE(p.frame.views.size(), 2u);
  const int n = static_cast<int>(p.frame.views.size());
  std::vector<Hypothesis> solo(static_cast<std::size_t>(n)), batch;
  for (int v = 0; v < n; ++v) {
    std::vector<Hypothesis> one{TrueHypothesis(p.frame, v, p.truth)};
    batch.push_back(one[0]);
    batch.push_back(one[0]);  // the same candidate twice: the same searches
    ExemplarVerifier verifier(ExemplarVerifierOptions{});
    verifier.Verify(p.frame, &one);
    ASSERT_EQ(one.size(), 1u) << "view " << v;
    solo[static_cast<std::size_t>(v)] = one[0];
    const EpipolarSearchStats& st = verifier.last_search_stats();
    EXPECT_EQ(st.searches, n - 1);
    EXPECT_EQ(st.distinct, n - 1);
    EXPECT_GT(st.scored, 0);
    EXPECT_LE(st.scored, st.pixels);
  }
  ExemplarVerifier verifier(ExemplarVerifierOptions{});
  verifier.Verify(p.frame, &batch);
  const EpipolarSearchStats& st = verifier.last_search_stats();
  EXPECT_EQ(st.searches, 2 * n * (n - 1));
  EXPECT_LE(st.distinct, n * (n - 1));
  EXPECT_GE(st.distinct, n - 1);
  ASSERT_FALSE(batch.empty());
  for (const Hypothesis& h : batch) {
    const Hypothesis& alone = solo[static_cast<std::size_t>(h.source_view)];
    EXPECT_EQ(h.log_exemplar, alone.log_exemplar) << "view " << h.source_view;
    EXPECT_EQ(h.pose.vector(), alone.pose.vector()) << "view " << h.source_view;
  }
}

TEST(Cascade, RenderVerifierRanksTheTruePoseAbovePerturbedOnes) {
  const Fixture& fx = Clean();
  PreparedFrame p = Prepare(1);
  ASSERT_GE(p.frame.views.size(), 2u);
  std::mt19937 rng(testing::TestSeed());
  std::normal_distribution<double> n(0.0, 1.0);
  std::vector<Hypothesis> hyps(1);
  hyps[0].pose = p.truth;
  for (int k = 0; k < 30; ++k) {
    Hypothesis h;
    sq::UpperBodyPose::Vector v = p.truth.vector();
    for (int i = 0; i < 3; ++i) v[i] += 0.08 * n(rng);                 // position, 8 cm
    for (int i = 3; i < sq::kUpperBodyPoseDim; ++i) v[i] += 0.25 * n(rng);  // angles, 14 deg
    h.pose = sq::UpperBodyPose(v);
    h.key = 1 + static_cast<std::uint64_t>(k);
    hyps.push_back(h);
  }
  for (Hypothesis& h : hyps) FillLocations(fx.shape, &h);
  RenderVerifier verifier(RenderVerifierOptions{}, fx.shape);
  verifier.Verify(p.frame, &hyps);
  ASSERT_EQ(hyps.size(), 31u);
  EXPECT_EQ(hyps[0].key, 0u) << "the true pose is not ranked first";
}

// With exemplar_evidence the rank is (M4) times (M1): the same render
// scores, log_score gains log_exemplar, and a hypothesis far better by (M1)
// overtakes the true pose that (M4) alone ranks first.
TEST(Cascade, RenderVerifierWithExemplarEvidenceRanksByBothPosteriors) {
  const Fixture& fx = Clean();
  PreparedFrame p = Prepare(1);
  ASSERT_GE(p.frame.views.size(), 2u);
  std::vector<Hypothesis> hyps(2);
  hyps[0].pose = p.truth;
  hyps[0].key = 0;
  sq::UpperBodyPose::Vector v = p.truth.vector();
  v[0] += 0.12;  // 12 cm to the side
  hyps[1].pose = sq::UpperBodyPose(v);
  hyps[1].key = 1;
  for (Hypothesis& h : hyps) FillLocations(fx.shape, &h);
  RenderVerifierOptions alone;
  alone.exemplar_evidence = false;
  RenderVerifier m4(alone, fx.shape);
  std::vector<Hypothesis> probe = hyps;
  m4.Score(p.frame, &probe);
  const double render_gap = probe[0].log_render - probe[1].log_render;
  ASSERT_GT(render_gap, 0.0) << "(M4) alone must prefer the truth here";
  // (M1) favours the shifted pose by more than (M4) favours the truth.
  hyps[0].log_exemplar = -2.0 * render_gap - 1.0;
  hyps[1].log_exemplar = 0.0;
  // Off: (M1) is ignored, the truth stays first.
  std::vector<Hypothesis> plain = hyps;
  m4.Verify(p.frame, &plain);
  ASSERT_EQ(plain.size(), 2u);
  EXPECT_EQ(plain[0].key, 0u);
  for (const Hypothesis& h : plain) EXPECT_DOUBLE_EQ(h.log_score, h.log_render + h.log_cues);
  RenderVerifierOptions with;
  with.exemplar_evidence = true;
  RenderVerifier(with, fx.shape).Verify(p.frame, &hyps);
  ASSERT_EQ(hyps.size(), 2u);
  EXPECT_EQ(hyps[0].key, 1u);
  for (const Hypothesis& h : hyps) {
    const Hypothesis& same = plain[h.key == plain[0].key ? 0 : 1];
    EXPECT_EQ(h.log_render, same.log_render);
    EXPECT_DOUBLE_EQ(h.log_score, h.log_render + h.log_cues + h.log_exemplar);
  }
}

}  // namespace
}  // namespace mvpose

namespace mvpose {
namespace {

// A fast configuration for the end-to-end runs (fewer hypotheses per stage).

TEST(Cascade, MonotoneLikelihoodNeverPenalisesABetterFit) {
  exemplar::DensitySet set;
  exemplar::Density target, nontarget;
  target.family = nontarget.family = exemplar::DensityFamily::kLogNormal;
  target.mu = std::log(7.0);
  target.sigma = 0.16;
  nontarget.mu = std::log(10.0);
  nontarget.sigma = 0.25;
  set.Set(RenderVerifier::kTargetDensity, target);
  set.Set(RenderVerifier::kNonTargetDensity, nontarget);
  const exemplar::MonotoneLogRatio ratio(target, nontarget);
  PersonFrame frame;
  frame.render_likelihoods = &set;
  frame.render_ratio = &ratio;
  frame.render_prior_target = 0.01;
  auto lik = [&](const std::vector<float>& o, bool monotone) {
    Hypothesis h;
    RenderVerifier::ScoreFromViews(frame, o, &h, monotone);
    return h.log_likelihood;
  };
  const std::vector<float> better{4, 5, 6}, typical{7, 7, 7}, worse{8, 9, 10};
  // As learned, (M5) prefers the typical score to the better fit.
  EXPECT_LT(lik(better, false), lik(typical, false) - 5);
  // Held at the mode: the better fit is as likely as the mode, the worse less.
  const double mode = std::exp(target.mu - target.sigma * target.sigma);
  EXPECT_NEAR(lik(better, true), 3 * target.LogPdf(mode), 1e-9);
  EXPECT_GE(lik(better, true), lik(typical, true));
  EXPECT_GT(lik(typical, true), lik(worse, true));
  EXPECT_DOUBLE_EQ(lik(worse, true), lik(worse, false));
}

// Direction of the shoulder line (right to left) in the ground plane.
Eigen::Vector2d ShoulderLine(const sq::BodyShape& shape, const sq::UpperBodyPose& pose) {
  const sq::PosedBody b = sq::PoseBody(shape, pose);
  return (b.JointOf(sq::Joint::kLeftShoulder) - b.JointOf(sq::Joint::kRightShoulder)).head<2>().normalized();
}

TEST(Cascade, TwinTestTurnsATurnedPoseBackToTheTruth) {
  // Started from the truth's front/back-turned twin, local optimisation
  // alone stays turned (the silhouettes agree); with optimise.twins it
  // compares the optimised twin of its result, i.e. the truth, and keeps it.
  const Fixture& fx = Clean();
  int turned_back = 0, frames = 0;
  for (int f = 0; f < 4; ++f) {
    PreparedFrame p = Prepare(f);
    ASSERT_GE(p.frame.views.size(), 2u);
    const sq::UpperBodyPose twin = tracking::TurnedTwin(fx.shape, p.truth);
    const Eigen::Vector2d truth_line = ShoulderLine(fx.shape, p.truth);
    ASSERT_LT(ShoulderLine(fx.shape, twin).dot(truth_line), -0.9);
    PipelineConfig config;
    Recogniser plain(*fx.model, fx.dataset->calibration(), config);
    config.Set("optimise.twins", "true");
    Recogniser with_twins(*fx.model, fx.dataset->calibration(), config);
    const sq::UpperBodyPose kept = plain.OptimisePoses(p.frame, {twin}).at(0);
    const sq::UpperBodyPose tested = with_twins.OptimisePoses(p.frame, {twin}).at(0);
    EXPECT_LT(ShoulderLine(fx.shape, kept).dot(truth_line), 0.0) << "frame " << f;
    ++frames;
    if (ShoulderLine(fx.shape, tested).dot(truth_line) > 0.9) {
      ++turned_back;
      EXPECT_LT(sq::PoseDistance(sq::PoseBody(fx.shape, tested), sq::PoseBody(fx.shape, p.truth)), 0.06)
          << "frame " << f;
    }
  }
  EXPECT_EQ(turned_back, frames);
}

TEST(Cascade, ABoundedLeafDtCacheGivesTheSameRankingAsAnUnboundedOne) {
  // The leaf DTs are rebuilt identically after they are dropped, so the
  // whole cascade ranks the same with a cache far smaller than one frame
  // needs (memory.leaf_dt_cache_mib = 1) as without a bound.
  const Fixture& fx = Clean();
  auto rank = [&](int mib, std::int64_t* dropped) {
    RecognitionModel model = *fx.model;  // a cache of its own
    model.leaf_dts = std::make_shared<exemplar::LeafDistanceTransforms>(
        *model.tree, model.build.view.orientation_bins, model.build.orientation_tolerance_bins,
        model.build.dt_truncation, model.build.dt_margin);
    PipelineConfig config = FastConfig();
    config.Set("memory.leaf_dt_cache_mib", std::to_string(mib));
    Recogniser rec(model, fx.dataset->calibration(), config);
    EXPECT_EQ(model.leaf_dts->max_bytes(), std::int64_t{mib} * 1024 * 1024);
    std::vector<cv::Mat> masks;
    for (int c = 0; c < fx.dataset->NumCameras(); ++c) masks.push_back(fx.dataset->LoadMask(c, 0));
    const FramePreprocessing pre = rec.PreprocessWithMasks(0, fx.dataset->LoadFrame(0), masks);
    EXPECT_EQ(pre.blobs.size(), 1u);
    if (pre.blobs.empty()) return std::vector<Hypothesis>{};
    const PersonFrame frame = rec.MakePersonFrame(0, rec.MakeViews(pre.blobs[0]), pre.blobs[0]);
    StageTimings timings;
    std::vector<Hypothesis> ranked = rec.RecognisePerson(frame, &timings, {}, 0);
    *dropped = model.leaf_dts->dropped();
    // Every DT built above the bound shrank the cache before its Get returned.
    if (mib > 0) {
      EXPECT_LE(model.leaf_dts->bytes(), model.leaf_dts->max_bytes());
    }
    return ranked;
  };
  std::int64_t dropped_unbounded = 0, dropped_bounded = 0;
  const std::vector<Hypothesis> unbounded = rank(0, &dropped_unbounded);
  const std::vector<Hypothesis> bounded = rank(1, &dropped_bounded);
  EXPECT_EQ(dropped_unbounded, 0);
  EXPECT_GT(dropped_bounded, 0);  // the bound was reached
  ASSERT_FALSE(unbounded.empty());
  ASSERT_EQ(bounded.size(), unbounded.size());
  for (std::size_t i = 0; i < unbounded.size(); ++i) {
    EXPECT_EQ(bounded[i].log_score, unbounded[i].log_score) << "rank " << i;
    EXPECT_EQ(bounded[i].log_exemplar, unbounded[i].log_exemplar) << "rank " << i;
    EXPECT_EQ(bounded[i].log_selection, unbounded[i].log_selection) << "rank " << i;
    EXPECT_EQ(bounded[i].pose.vector(), unbounded[i].pose.vector()) << "rank " << i;
  }
  PipelineConfig bad;
  bad.Set("memory.leaf_dt_cache_mib", "-2");
  EXPECT_THROW({ Recogniser rec(*fx.model, fx.dataset->calibration(), bad); }, std::invalid_argument);
}

TEST(Training, RenderingClassesAlsoLearnFromLocallyOptimisedPoses) {
  const Fixture& fx = Clean();
  RecognitionModel model = RecognitionModel::FromTree(fx.model->tree, fx.shape);
  TreeTrainingOptions options;
  options.datasets = {fx.dataset->dir()};
  options.use_true_masks = true;
  options.frame_step = 1;
  options.render_nontarget_per_frame = 10;
  options.render_target_per_frame = 5;
  options.render_optimised = true;
  options.config.optimise_iterations = 40;
  TreeTrainingReport report;
  TrainRecognitionModel(&model, options, &report);
  ASSERT_EQ(report.frames, 4);
  EXPECT_TRUE(model.has_render_classes);
  // The optimised truth stays correct on this clean scene, in every frame
  // and view; wrong hypotheses mostly stay wrong.
  EXPECT_GE(report.render_optimised_targets, 4 * 3);
  EXPECT_GT(report.render_optimised_nontargets, 0);
  // At most 10 wrong hypotheses per frame, each scored in 3 views, before
  // and after optimisation.
  EXPECT_LE(report.render_nontarget - report.render_optimised_nontargets, 4 * 10 * 3);
  EXPECT_LE(report.render_optimised_targets + report.render_optimised_nontargets, 4 * (1 + 5 + 10) * 3);
  // Targets fit better than non-targets.
  EXPECT_GT(report.render_truth_mean, 0);
  EXPECT_GT(report.render_optimised_target_mean, 0);
  auto median = [](const exemplar::Density& d) {
    return d.family == exemplar::DensityFamily::kLogNormal ? std::exp(d.mu) : d.mu;
  };
  EXPECT_LT(median(model.likelihoods.Get(RenderVerifier::kTargetDensity)),
            median(model.likelihoods.Get(RenderVerifier::kNonTargetDensity)));
  const std::string text = report.ToString();
  EXPECT_NE(text.find("after local optimisation"), std::string::npos) << text;
}

TEST(Cascade, SingleFrameRunFindsTheTruthAmongTheBestTen) {
  const Fixture& fx = Clean();
  testing::TempDir out;
  RunOptions options;
  options.out = out.path() / "poses.jsonl";
  options.config = FastConfig();
  options.mode = RunOptions::Mode::kSingle;
  options.use_true_masks = true;
  options.stage_report_k = {1, 10};
  const RunSummary summary = RunDataset(*fx.dataset, *fx.model, options);
  EXPECT_EQ(summary.frames, 4);
  const std::vector<FrameRecord> records = ReadFrameRecords(options.out);
  ASSERT_EQ(records.size(), 4u);
  std::cout << summary.stages.ToTable();
  const auto& last = summary.stages.sum.at("local_optimisation");
  const int n = summary.stages.count.at("local_optimisation");
  ASSERT_EQ(n, 4);
  // Clean frames of the generic body with true masks: the best of the top
  // 10 after the whole cascade is within the tiny tree's resolution (45 deg
  // headings, 3 arm angles), far below the 30-50 cm of a wrong pose.
  EXPECT_LT(last[1] / n, 0.15) << summary.stages.ToTable();
  for (const FrameRecord& r : records) {
    ASSERT_EQ(r.people.size(), 1u);
    const Eigen::Vector3d truth = fx.truth.at(static_cast<std::size_t>(r.frame)).people.at(0).position;
    EXPECT_LT((r.people[0].position - truth).norm(), 0.5) << "frame " << r.frame;
  }
}

TEST(Cascade, TrackingRunWritesTrajectoriesAndTheDetectionsOnlyBaseline) {
  const Fixture& fx = Clean();
  testing::TempDir out;
  RunOptions options;
  options.out = out.path() / "poses.jsonl";
  options.detections_only_out = out.path() / "detections.jsonl";
  options.config = FastConfig();
  options.mode = RunOptions::Mode::kTrack;
  options.use_true_masks = true;
  options.candidates = 5;
  options.stage_report_k = {1, 10};
  const RunSummary summary = RunDataset(*fx.dataset, *fx.model, options);
  EXPECT_GT(summary.seconds.tracking, 0.0);
  EXPECT_EQ(summary.stages.count.count("tracking"), 1u);
  EXPECT_EQ(summary.stages.count.count("predictions"), 1u);  // frames 1..3 had predictions
  for (const auto& path : {options.out, options.detections_only_out}) {
    const std::vector<FrameRecord> records = ReadFrameRecords(path);
    ASSERT_EQ(records.size(), 4u) << path;
    for (const FrameRecord& r : records) {
      ASSERT_EQ(r.people.size(), 1u) << path << " frame " << r.frame;
      EXPECT_EQ(r.people[0].id, 0);  // one track through the sequence
      const Eigen::Vector3d truth = fx.truth.at(static_cast<std::size_t>(r.frame)).people.at(0).position;
      EXPECT_LT((r.people[0].position - truth).norm(), 0.5) << path << " frame " << r.frame;
    }
  }
  // Candidates of the tracker: trajectory ranks increase, probabilities
  // (with the best's) sum to 1.
  const std::vector<FrameRecord> records = ReadFrameRecords(options.out);
  const PersonRecord& p = records.back().people.at(0);
  ASSERT_FALSE(p.candidates.empty());
  ASSERT_TRUE(p.probability.has_value());
  double total = *p.probability;
  int previous_rank = 0;
  for (const CandidateRecord& c : p.candidates) {
    ASSERT_TRUE(c.trajectory_rank.has_value());
    EXPECT_GT(*c.trajectory_rank, previous_rank - 1);
    previous_rank = *c.trajectory_rank;
    ASSERT_TRUE(c.probability.has_value());
    total += *c.probability;
    EXPECT_TRUE(c.has_locations);
  }
  EXPECT_NEAR(total, 1.0, 1e-9);
  // Tracking refuses a frame step (the motion prior is per frame).
  options.frame_step = 2;
  EXPECT_THROW(RunDataset(*fx.dataset, *fx.model, options), std::invalid_argument);
}

TEST(TrackingExperiment, ComparesTheTrackersOnAGivenSceneAndPoolsTheErrors) {
  const Fixture& fx = Clean();
  testing::TempDir out;
  TrackingExperimentOptions options;
  options.out_dir = out.path() / "experiment";
  options.held_out.datasets = {fx.dataset->dir()};
  options.config = FastConfig();
  options.use_true_masks = true;
  options.papf_particles = 20;
  const TrackingExperimentReport report = RunTrackingExperiment(*fx.model, options);
  ASSERT_EQ(report.scenes.size(), 1u);
  const TrackingExperimentScene& scene = report.scenes[0];
  EXPECT_EQ(scene.frames, 4);
  EXPECT_TRUE(scene.has_papf);
  const std::filesystem::path dir = options.out_dir / scene.name;
  // Each column is the evaluation of the file it wrote.
  const std::pair<const TrackingExperimentRun*, const char*> runs[] = {
      {&scene.detections, "poses-detections.jsonl"}, {&scene.predictions, "poses-tracked.jsonl"},
      {&scene.papf, "poses-papf.jsonl"}};
  for (const auto& [run, file] : runs) {
    SCOPED_TRACE(file);
    const EvaluationResult e = Evaluate(ReadFrameRecords(dir / file), fx.truth);
    EXPECT_EQ(run->evaluation.matched, 4);
    EXPECT_DOUBLE_EQ(run->evaluation.mean_cm, e.mean_cm);
    EXPECT_GE(run->evaluation.turned_fraction, 0.0);
    EXPECT_LE(run->evaluation.turned_fraction, 1.0);
  }
  // One scene: the pooled rows are the scene's.
  EXPECT_EQ(report.predictions.count, 4);
  EXPECT_NEAR(report.predictions.mean_cm, scene.predictions.evaluation.mean_cm, 1e-9);
  EXPECT_NEAR(report.predictions.std_cm, scene.predictions.evaluation.std_cm, 1e-9);
  EXPECT_NEAR(report.papf.mean_cm, scene.papf.evaluation.mean_cm, 1e-9);
  EXPECT_FALSE(cv::imread((dir / "error.png").string()).empty());
  std::ifstream table(options.out_dir / "table.md");
  std::stringstream text;
  text << table.rdbuf();
  EXPECT_NE(text.str().find(scene.name), std::string::npos);
  EXPECT_NE(text.str().find("**all**"), std::string::npos);

  TrackingExperimentOptions bad = options;
  bad.out_dir.clear();
  EXPECT_THROW(RunTrackingExperiment(*fx.model, bad), std::invalid_argument);
}

TEST(OptimisationExperiment, PerturbedTruthMovesBackAndEveryTrialIsWritten) {
  const Fixture& fx = Clean();
  testing::TempDir out;
  OptimisationExperimentOptions options;
  options.out_dir = out.path() / "experiment";
  options.held_out.datasets = {fx.dataset->dir()};
  options.config = FastConfig();
  options.use_true_masks = true;
  options.frame_step = 2;
  options.levels = {0, 2, 5};
  options.trials = 3;
  const OptimisationExperimentReport report = RunOptimisationExperiment(*fx.model, options);
  ASSERT_EQ(report.frames, 2);
  ASSERT_EQ(report.trials.size(), 2u * (1 + 3 + 3));
  // The reference's claim (Fig. 3.14): the mean error drops at every noise
  // level; at the largest (5 cm per root coordinate, 10 degrees per angle)
  // by at least a fifth. The true pose itself stays within 2 cm.
  std::map<double, std::pair<double, double>> sums;
  std::map<double, int> counts;
  for (const OptimisationTrial& t : report.trials) {
    EXPECT_TRUE(t.frame == 0 || t.frame == 2) << t.frame;
    if (t.level == 0) {
      EXPECT_LT(t.before_cm, 0.5) << "the subject is the generic model: the truth fits";
      EXPECT_LT(t.after_cm, 2.0);
    }
    sums[t.level].first += t.before_cm;
    sums[t.level].second += t.after_cm;
    ++counts[t.level];
  }
  ASSERT_EQ(counts[5], 6);
  for (double level : {2.0, 5.0}) {
    SCOPED_TRACE(level);
    EXPECT_LT(sums[level].second, sums[level].first);
  }
  EXPECT_GT(sums[5].first / 6, 5.0);
  EXPECT_LT(sums[5].second, 0.8 * sums[5].first);
  std::ifstream csv(options.out_dir / "trials.csv");
  int lines = 0;
  for (std::string line; std::getline(csv, line);) ++lines;
  EXPECT_EQ(lines, 1 + static_cast<int>(report.trials.size()));
  EXPECT_FALSE(cv::imread((options.out_dir / "optimisation.png").string()).empty());
  std::ifstream table(options.out_dir / "table.md");
  std::stringstream text;
  text << table.rdbuf();
  EXPECT_NE(text.str().find("| 5.0 | 6 |"), std::string::npos) << text.str();

  OptimisationExperimentOptions bad = options;
  bad.levels.clear();
  EXPECT_THROW(RunOptimisationExperiment(*fx.model, bad), std::invalid_argument);
  bad = options;
  bad.config.optimise = false;
  EXPECT_THROW(RunOptimisationExperiment(*fx.model, bad), std::invalid_argument);
}

TEST(TrackingExperiment, ReusesAGeneratedSceneOnlyForTheSameSeedAndFrames) {
  SynthOptions so;
  so.seed = 91002;
  so.frames = 100;
  DatasetInfo info;
  info.num_frames = 72;  // the motion clip was shorter
  info.generator = R"({"program": "mvpose synth", "seed": 91002, "frames": 100, "frames_written": 72})";
  EXPECT_EQ(SceneReuseMismatch(info, so), "");
  so.seed = 91003;
  EXPECT_NE(SceneReuseMismatch(info, so).find("seed 91002"), std::string::npos);
  so.seed = 91002;
  so.frames = 40;
  EXPECT_NE(SceneReuseMismatch(info, so).find("100 frames"), std::string::npos);
  // Without a generator record: the frame count decides.
  info.generator = "";
  info.num_frames = 40;
  EXPECT_EQ(SceneReuseMismatch(info, so), "");
  info.num_frames = 39;
  EXPECT_NE(SceneReuseMismatch(info, so), "");
}

TEST(TrackingExperiment, HeadingRangeAndHeadingsOverTimeUnwrapFullTurns) {
  // The shoulder line turned by 10 degrees per frame for 40 frames: 390
  // degrees in all, across the +-180 seam several times.
  std::vector<FrameRecord> truth;
  const sq::BodyShape shape = sq::BodyShape::Generic();
  for (int f = 0; f < 40; ++f) {
    sq::FullBodyPose pose = sq::FullBodyPose::Canonical(Eigen::Vector3d(0, 0, 1.2));
    FrameRecord r;
    r.frame = f;
    r.people.push_back(PersonRecord::FromModel(0, pose, sq::PoseBody(shape, pose)));
    PersonRecord& p = r.people.back();
    const Eigen::Vector3d c = p.LocationOf(sq::Location::kTorsoCentre);
    const Eigen::AngleAxisd turn(f * 10.0 * M_PI / 180, Eigen::Vector3d::UnitZ());
    for (auto& l : p.locations) l = c + turn * (l - c);
    truth.push_back(r);
  }
  EXPECT_NEAR(HeadingRangeDegrees(truth), 390.0, 1e-6);

  // Estimates: one that follows the turn, one turned front to back
  // (rotated by another 180 degrees), one missing in frame 5 and 2 m away
  // in frame 6 (not a match).
  auto rotated = [&](const FrameRecord& r, double degrees, const Eigen::Vector3d& shift) {
    FrameRecord out = r;
    PersonRecord& p = out.people.front();
    const Eigen::Vector3d c = p.LocationOf(sq::Location::kTorsoCentre);
    const Eigen::AngleAxisd turn(degrees * M_PI / 180, Eigen::Vector3d::UnitZ());
    for (auto& l : p.locations) l = c + turn * (l - c) + shift;
    return out;
  };
  std::vector<FrameRecord> follows, turned, gaps;
  for (const FrameRecord& r : truth) {
    follows.push_back(rotated(r, 0, Eigen::Vector3d::Zero()));
    turned.push_back(rotated(r, 180, Eigen::Vector3d::Zero()));
    if (r.frame == 5) continue;
    gaps.push_back(rotated(r, 0, r.frame == 6 ? Eigen::Vector3d(2, 0, 0) : Eigen::Vector3d::Zero()));
  }
  const EvaluationResult ef = Evaluate(follows, truth), et = Evaluate(turned, truth), eg = Evaluate(gaps, truth);
  const HeadingSeries h = HeadingsOverTime(truth, {&ef, &et, &eg});
  ASSERT_EQ(h.frame.size(), 40u);
  ASSERT_EQ(h.estimates.size(), 3u);
  for (int f = 0; f < 40; ++f) {
    EXPECT_EQ(h.frame[f], f);
    EXPECT_NEAR(h.truth[f] - h.truth[0], 10.0 * f, 1e-6) << f;
    EXPECT_NEAR(h.estimates[0][f], h.truth[f], 1e-6) << f;
    EXPECT_NEAR(std::abs(h.estimates[1][f] - h.truth[f]), 180.0, 1e-6) << f;
    if (f == 5 || f == 6) {
      EXPECT_TRUE(std::isnan(h.estimates[2][f])) << f;
    } else {
      EXPECT_NEAR(h.estimates[2][f], h.truth[f], 1e-6) << f;
    }
  }
  truth.resize(1);
  EXPECT_NEAR(HeadingRangeDegrees(truth), 0.0, 1e-12);
}

}  // namespace
}  // namespace mvpose
