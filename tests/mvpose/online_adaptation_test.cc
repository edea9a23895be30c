// On-line shape adaptation in RunDataset and the adaptation experiment
// (the three-step procedure), with the tiny tree on a short scene whose
// subject differs from the generic model.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <vector>

#include "../test_utils.h"
#include "mvpose/adaptation.h"
#include "mvpose/adaptation_experiment.h"
#include "mvpose/evaluation.h"
#include "mvpose/sq/metrics.h"
#include "tiny_fixture.h"

namespace mvpose {
namespace {

using testfx::Clean;
using testfx::FastConfig;
using testfx::Fixture;

// FastConfig with a budget on exemplar matching: the tiny tree has no
// learned likelihoods, and the chamfer fallback lets the traversal visit
// much of the tree. These tests check the wiring, not the accuracy.
PipelineConfig LightConfig() {
  PipelineConfig c = FastConfig();
  c.generator.match.max_evaluations = 150000;
  c.Set("select.max_candidates", "1500");
  c.Set("verify_exemplar.max_keep", "150");
  c.Set("verify_render.max_keep", "60");
  c.Set("optimise.top", "5");
  return c;
}

// A short scene whose subject differs from the generic model (the tree
// of Clean() recognises it): the adaptation experiment and the on-line
// adaptation.
const Dataset& OtherSubject() {
  static const std::unique_ptr<testing::TempDir> dir = std::make_unique<testing::TempDir>();
  static const std::unique_ptr<Dataset> dataset = [] {
    SynthOptions so;
    so.out_dir = dir->path() / "scene";
    so.frames = 6;
    so.seed = 11;
    so.clutter = 0;
    so.noise_sigma = 0;
    so.blur_sigma = 0;
    so.background_frames = 0;
    GenerateScene(so);
    return std::make_unique<Dataset>(Dataset::Open(so.out_dir));
  }();
  return *dataset;
}

std::vector<FrameRecord> FramesFrom(const std::vector<FrameRecord>& records, int lo, int hi) {
  std::vector<FrameRecord> out;
  for (const FrameRecord& r : records)
    if (r.frame >= lo && r.frame < hi) out.push_back(r);
  return out;
}

TEST(Adaptation, DominantPersonRecordsKeepsOnePersonPerFrame) {
  auto person = [](int id, double x) {
    PersonRecord p;
    p.id = id;
    p.position = Eigen::Vector3d(x, 0, 1);
    return p;
  };
  std::vector<FrameRecord> records(4);
  for (int f = 0; f < 4; ++f) records[f].frame = f;
  records[0].people = {person(3, 0.0)};
  records[1].people = {person(5, 9.0), person(3, 0.1)};  // a false positive first
  records[2].people = {};
  records[3].people = {person(4, 0.2)};  // the tracker lost and found the person
  const std::vector<FrameRecord> one = DominantPersonRecords(records);
  ASSERT_EQ(one.size(), 3u);
  EXPECT_EQ(one[0].frame, 0);
  EXPECT_EQ(one[1].frame, 1);
  EXPECT_EQ(one[2].frame, 3);
  for (const FrameRecord& r : one) {
    ASSERT_EQ(r.people.size(), 1u);
    EXPECT_EQ(r.people[0].id, 0);
  }
  EXPECT_DOUBLE_EQ(one[1].people[0].position.x(), 0.1);  // id 3, not the false positive
  EXPECT_DOUBLE_EQ(one[2].people[0].position.x(), 0.2);
  // One of the three frames with people holds two: on-line adaptation
  // skips scenes where this exceeds max_crowded_share.
  EXPECT_DOUBLE_EQ(CrowdedShare(records), 1.0 / 3);
  EXPECT_DOUBLE_EQ(CrowdedShare({}), 0.0);
}

TEST(Adaptation, OnlineAdaptationRecognisesWithTheAdaptedShape) {
  const Fixture& fx = Clean();
  const Dataset& ds = OtherSubject();
  const sq::BodyShape subject = *SubjectShapeOfPerson(ds, 0);
  testing::TempDir out;
  RunOptions options;
  options.out = out.path() / "poses.jsonl";
  options.config = LightConfig();
  options.mode = RunOptions::Mode::kTrack;
  options.use_true_masks = true;
  options.online_adaptation.enabled = true;
  options.online_adaptation.start = 3;
  options.online_adaptation.every = 2;
  options.online_adaptation.frames = 2;
  options.online_adaptation.shape_out = out.path() / "shape.json";
  const RunSummary summary = RunDataset(ds, *fx.model, options);
  ASSERT_EQ(summary.adaptations.size(), 2u);  // after 3 and 5 frames
  EXPECT_EQ(summary.adaptations[0].frame, 2);
  EXPECT_EQ(summary.adaptations[1].frame, 4);
  ASSERT_TRUE(summary.adaptations[0].adapted) << summary.adaptations[0].note;
  EXPECT_EQ(summary.adaptations[0].selected_frames.size(), 2u);
  EXPECT_GT(summary.seconds.adaptation, 0.0);
  for (const OnlineAdaptationStep& step : summary.adaptations) {
    ASSERT_TRUE(step.vertex_error_cm.has_value());
    if (step.adapted) {
      EXPECT_EQ(step.selected_frames.size(), 2u);
    }
    for (int f : step.selected_frames) EXPECT_LE(f, step.frame);  // only frames recovered so far
  }
  EXPECT_NEAR(*summary.adaptations.back().vertex_error_cm, 100 * sq::ModelVertexError(summary.final_shape, subject),
              1e-9);
  EXPECT_GT(sq::ModelVertexError(summary.final_shape, sq::BodyShape::Generic()), 1e-3);
  EXPECT_LT(sq::ModelVertexError(sq::ReadBodyShape(options.online_adaptation.shape_out), summary.final_shape), 1e-9);
  // Every frame has its person; the last frames (the final back-tracked
  // path) are written with the adapted shape.
  const std::vector<FrameRecord> records = ReadFrameRecords(options.out);
  ASSERT_EQ(records.size(), 6u);
  const PersonRecord& last = records.back().people.at(0);
  const sq::PosedBody adapted = sq::PoseBody(summary.final_shape, last.full_pose);
  const sq::PosedBody generic = sq::PoseBody(sq::BodyShape::Generic(), last.full_pose);
  const PersonRecord with_adapted = PersonRecord::FromModel(0, last.full_pose, adapted);
  const PersonRecord with_generic = PersonRecord::FromModel(0, last.full_pose, generic);
  double to_adapted = 0, to_generic = 0;
  for (int l = 0; l < sq::kNumLocations; ++l) {
    to_adapted = std::max(to_adapted, (last.locations[l] - with_adapted.locations[l]).norm());
    to_generic = std::max(to_generic, (last.locations[l] - with_generic.locations[l]).norm());
  }
  EXPECT_LT(to_adapted, 1e-6);
  EXPECT_GT(to_generic, 1e-3);
  std::cout << "[ online   ] " << OnlineAdaptationTable(summary.adaptations);

  // Invalid options are refused before any frame.
  options.online_adaptation.every = 0;
  EXPECT_THROW(RunDataset(ds, *fx.model, options), std::invalid_argument);
}

// Two subjects in every frame: the frames hold several people, so no
// check adapts (max_crowded_share) and the run goes on with the model's
// shape.
TEST(Adaptation, OnlineAdaptationSkipsASceneWithSeveralPeople) {
  const Fixture& fx = Clean();
  testing::TempDir dir;
  SynthOptions so;
  so.out_dir = dir.path() / "scene";
  so.frames = 3;
  so.people = 2;
  so.seed = 12;
  so.clutter = 0;
  so.noise_sigma = 0;
  so.blur_sigma = 0;
  so.background_frames = 0;
  const SynthSummary synth = GenerateScene(so);
  std::cout << "[ two      ] closest torso distance " << synth.subjects.at(0).min_distance_to_others_m << " m\n";
  const Dataset ds = Dataset::Open(so.out_dir);
  RunOptions options;
  options.out = dir.path() / "poses.jsonl";
  options.config = LightConfig();
  options.config.preprocess.max_people = 2;
  options.mode = RunOptions::Mode::kTrack;
  options.use_true_masks = true;
  options.online_adaptation.enabled = true;
  options.online_adaptation.start = 2;
  options.online_adaptation.every = 1;
  options.online_adaptation.frames = 2;
  const RunSummary summary = RunDataset(ds, *fx.model, options);
  const std::vector<FrameRecord> records = ReadFrameRecords(options.out);
  const double crowded = CrowdedShare(records);
  std::cout << "[ two      ] " << 100 * crowded << " % of the frames hold several people\n"
            << OnlineAdaptationTable(summary.adaptations);
  ASSERT_GT(crowded, options.online_adaptation.max_crowded_share);
  ASSERT_EQ(summary.adaptations.size(), 2u);  // after 2 and 3 frames
  for (const OnlineAdaptationStep& step : summary.adaptations) {
    EXPECT_FALSE(step.adapted);
    EXPECT_TRUE(step.selected_frames.empty());
    EXPECT_NE(step.note.find("several people"), std::string::npos) << step.note;
  }
  EXPECT_EQ(summary.final_shape.AsVector(), fx.model->shape.AsVector());
}

TEST(Adaptation, SetModelRefusesATreeWithAnotherExemplarScale) {
  const Fixture& fx = Clean();
  Recogniser rec(*fx.model, fx.dataset->calibration(), FastConfig());
  RecognitionModel other = RecognitionModel::FromTree(fx.model->tree, fx.shape);
  rec.SetModel(other);
  EXPECT_EQ(&rec.model(), &other);
  RecognitionModel coarser = RecognitionModel::FromTree(fx.model->tree, fx.shape);
  coarser.build.view.pixels_per_metre *= 2;
  EXPECT_THROW(rec.SetModel(coarser), std::invalid_argument);
  EXPECT_EQ(&rec.model(), &other);
}

TEST(AdaptationExperiment, EachRowIsTheEvaluationOfTheFileItWrote) {
  const Fixture& fx = Clean();
  const Dataset& ds = OtherSubject();
  const sq::BodyShape subject = *SubjectShapeOfPerson(ds, 0);
  const std::vector<FrameRecord> truth = ds.LoadGroundTruth();
  testing::TempDir out;
  AdaptationExperimentOptions options;
  options.out_dir = out.path() / "experiment";
  options.held_out.datasets = {ds.dir()};
  options.config = LightConfig();
  options.use_true_masks = true;
  options.adapt_frames = 2;
  options.selections = {adapt::FrameSelectionMethod::kOurs, adapt::FrameSelectionMethod::kRandom};
  options.random_repetitions = 2;
  options.optimizers = {adapt::ShapeOptimizer::kSmd, adapt::ShapeOptimizer::kLbfgs};
  options.recover_true_shape = false;
  options.online = true;
  options.online_options.start = 3;
  options.online_options.every = 2;
  const AdaptationExperimentReport report = RunAdaptationExperiment(*fx.model, options);
  ASSERT_EQ(report.scenes.size(), 1u);
  const AdaptationExperimentScene& scene = report.scenes[0];
  EXPECT_EQ(scene.train_first, 0);
  EXPECT_EQ(scene.train_end, 3);
  EXPECT_EQ(scene.test_end, 6);
  EXPECT_NEAR(scene.generic_vertex_error_cm, 100 * sq::ModelVertexError(sq::BodyShape::Generic(), subject), 1e-9);
  const std::filesystem::path dir = options.out_dir / scene.name;
  // ours, ours + lbfgs, random x 2.
  ASSERT_EQ(scene.shapes.size(), 4u);
  EXPECT_EQ(scene.shapes[1].label, "ours+lbfgs");
  EXPECT_EQ(scene.shapes[1].optimizer, adapt::ShapeOptimizer::kLbfgs);
  EXPECT_EQ(scene.shapes[1].selected_frames, scene.shapes[0].selected_frames);  // the same frames
  const std::vector<FrameRecord> train =
      DominantPersonRecords(FramesFrom(ReadFrameRecords(dir / "poses-generic-train.jsonl"), 0, 3));
  for (const AdaptationExperimentShape& s : scene.shapes) {
    SCOPED_TRACE(s.label);
    ASSERT_EQ(s.selected_frames.size(), 2u);
    for (int f : s.selected_frames) {
      EXPECT_GE(f, 0);
      EXPECT_LT(f, 3);  // the training part only
    }
    EXPECT_EQ(s.file.parent_path(), dir);
    const sq::BodyShape written = sq::ReadBodyShape(s.file);
    EXPECT_NEAR(s.vertex_error_cm, 100 * sq::ModelVertexError(written, subject), 1e-6);
    // The input error: the generic recovery on exactly the selected frames.
    std::vector<FrameRecord> est, gt;
    for (int f : s.selected_frames) {
      est.push_back(FramesFrom(train, f, f + 1).at(0));
      gt.push_back(truth.at(f));
    }
    EXPECT_EQ(s.input.matched, 2);
    EXPECT_DOUBLE_EQ(s.input.mean_cm, Evaluate(est, gt).mean_cm);
  }
  // Recoveries: generic, ours, the random repetition nearest the mean, and
  // the on-line adaptation of the whole scene.
  ASSERT_EQ(scene.recoveries.size(), 4u);
  EXPECT_EQ(scene.recoveries[3].label, "on-line");
  EXPECT_NEAR(scene.recoveries[3].vertex_error_cm,
              100 * sq::ModelVertexError(sq::ReadBodyShape(dir / "shape-online.json"), subject), 1e-6);
  EXPECT_EQ(scene.recoveries[0].label, "generic");
  EXPECT_EQ(scene.recoveries[1].label, "ours");
  const double mean = (scene.shapes[2].vertex_error_cm + scene.shapes[3].vertex_error_cm) / 2;
  const AdaptationExperimentShape& nearest =
      std::abs(scene.shapes[2].vertex_error_cm - mean) <= std::abs(scene.shapes[3].vertex_error_cm - mean)
          ? scene.shapes[2]
          : scene.shapes[3];
  EXPECT_EQ(scene.recoveries[2].label, nearest.label);
  const std::vector<FrameRecord> test_truth = FramesFrom(truth, 3, 6);
  for (const AdaptationExperimentRecovery& r : scene.recoveries) {
    SCOPED_TRACE(r.label);
    EXPECT_EQ(r.file.parent_path(), dir);
    const std::vector<FrameRecord> records = ReadFrameRecords(r.file);
    // The on-line run covers the whole scene; each is evaluated on the test part.
    ASSERT_EQ(records.size(), r.label == "on-line" ? 6u : 3u);
    EXPECT_EQ(records.front().frame, r.label == "on-line" ? 0 : 3);
    EXPECT_EQ(r.evaluation.matched + r.evaluation.missing, 3);
    EXPECT_DOUBLE_EQ(r.evaluation.mean_cm, Evaluate(FramesFrom(records, 3, 6), test_truth).mean_cm);
  }
  std::ifstream table(options.out_dir / "table.md");
  std::stringstream text;
  text << table.rdbuf();
  for (const char* label : {"ours+lbfgs", "random-1of2", "Pooled over the scenes' test parts"})
    EXPECT_NE(text.str().find(label), std::string::npos) << label;
  // The body dimensions of the shapes as written.
  std::vector<std::pair<std::string, sq::BodyShape>> columns = {{"generic", fx.model->shape}, {"subject", subject}};
  for (const AdaptationExperimentShape& sh : scene.shapes) columns.emplace_back(sh.label, sq::ReadBodyShape(sh.file));
  EXPECT_NE(text.str().find(BodyDimensionsTable(columns)), std::string::npos) << text.str();

  // A generic recovery that is not there, an invalid split.
  AdaptationExperimentOptions bad = options;
  bad.generic_poses_dir = out.path() / "nowhere";
  EXPECT_THROW(RunAdaptationExperiment(*fx.model, bad), std::runtime_error);
  bad = options;
  bad.train_fraction = 1.0;
  EXPECT_THROW(RunAdaptationExperiment(*fx.model, bad), std::invalid_argument);
}

}  // namespace
}  // namespace mvpose
