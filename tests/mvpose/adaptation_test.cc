#include "mvpose/adaptation.h"
#include "mvpose/adapt/shape_objective.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "mvpose/adapt/anthropometry.h"
#include "mvpose/adapt/contour_objective.h"
#include "mvpose/overlay.h"
#include "mvpose/selection_experiment.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/metrics.h"
#include "mvpose/synth.h"
#include "mvpose/tracking/inverse_kinematics.h"
#include "test_utils.h"

namespace mvpose {
namespace {

namespace pi = sq::pose_index;
namespace fs = std::filesystem;
constexpr double kDeg = 3.14159265358979323846 / 180;

// One small synthetic scene for the suite: reference cameras at half
// resolution, one subject, frames 0.5 s apart (varied poses).
class AdaptationTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new fs::path(fs::temp_directory_path() / ("mvpose_adaptation_test_" + std::to_string(::getpid())));
    fs::remove_all(*root_);
    SynthOptions o;
    o.out_dir = *root_ / "scene";
    o.frames = 6;
    o.width = 390;
    o.height = 290;
    o.clutter = 1;
    o.fps = 2.0;
    o.seed = 3;
    o.threads = 2;
    o.background_frames = 3;
    const auto t0 = std::chrono::steady_clock::now();
    GenerateScene(o);
    std::printf("[ scene    ] generated in %.1f s\n",
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    dataset_ = new Dataset(Dataset::Open(o.out_dir));
  }
  static void TearDownTestSuite() {
    delete dataset_;
    std::error_code ec;
    fs::remove_all(*root_, ec);
    delete root_;
  }
  static fs::path* root_;
  static Dataset* dataset_;
};
fs::path* AdaptationTest::root_ = nullptr;
Dataset* AdaptationTest::dataset_ = nullptr;

// The mean DT value at the visible rim vertices of `shape` in `pose`, per view.
std::vector<double> RimDistances(const sq::BodyShape& shape, const sq::FullBodyPose& pose,
                                 const adapt::AdaptationFrame& frame) {
  adapt::ContourModelOptions mo;
  mo.full_body = true;
  mo.vertex_spacing = 0.02;
  adapt::ContourObjective objective(std::make_shared<const adapt::ContourModel>(shape, mo));
  std::vector<double> out;
  for (const adapt::AdaptationView& v : frame.views) {
    const std::vector<adapt::DistanceMap> one = {v.distance};
    const adapt::RimSet rim = objective.FindRim(pose, one);
    out.push_back(objective.Evaluate(pose, one, rim));
  }
  return out;
}

TEST(StandingPose, LegsHangVerticallyAndTheUpperBodyIsKept) {
  sq::UpperBodyPose upper = sq::UpperBodyPose::Canonical(Eigen::Vector3d(0.5, -0.3, 1.1));
  upper[pi::kTorsoTheta] += 12 * kDeg;  // leaning
  upper[pi::kTorsoPsi] = 40 * kDeg;
  upper[pi::kLeftElbow] = 30 * kDeg;
  const sq::BodyShape shape = sq::BodyShape::Generic();
  const sq::FullBodyPose full = StandingPose(shape, upper);
  const sq::PosedBody body = sq::PoseBody(shape, full);
  const sq::PosedBody ref = sq::PoseBody(shape, upper);
  for (auto [hip, knee, ankle] : {std::tuple{sq::Joint::kLeftHip, sq::Joint::kLeftKnee, sq::Joint::kLeftAnkle},
                                  std::tuple{sq::Joint::kRightHip, sq::Joint::kRightKnee, sq::Joint::kRightAnkle}}) {
    const Eigen::Vector3d leg = body.JointOf(ankle) - body.JointOf(hip);
    EXPECT_LT(std::acos(std::clamp(-leg.normalized().z(), -1.0, 1.0)), 1e-6);
    // Straight knee: the knee lies on the hip-ankle segment.
    const Eigen::Vector3d thigh = body.JointOf(knee) - body.JointOf(hip);
    EXPECT_LT(thigh.cross(leg).norm() / leg.norm(), 1e-9);
    // The hips are where the torso puts them.
    EXPECT_LT((body.JointOf(hip) - ref.JointOf(hip)).norm(), 1e-12);
  }
  // The straight-legs-in-the-torso-frame pose would lean with the torso.
  const sq::PosedBody leaning = sq::PoseBody(shape, upper.ToFullBody());
  const Eigen::Vector3d lean_leg = leaning.JointOf(sq::Joint::kLeftAnkle) - leaning.JointOf(sq::Joint::kLeftHip);
  EXPECT_GT(std::acos(-lean_leg.normalized().z()), 5 * kDeg);
  for (int i = 0; i < sq::kUpperBodyPoseDim; ++i) {
    sq::UpperBodyPose canon = upper;
    canon.Canonicalize();
    EXPECT_NEAR(sq::WrapAngle(full[i] - canon[i]), 0, 1e-12) << i;
  }
}

TEST_F(AdaptationTest, DistanceMapsAreSmallAtTheTrueContour) {
  const Dataset& ds = *dataset_;
  const std::vector<FrameRecord> gt = ds.LoadGroundTruth();
  const std::optional<sq::BodyShape> truth = SubjectShapeOfPerson(ds, 0);
  ASSERT_TRUE(truth.has_value());
  AdaptationFrameOptions options;
  const AdaptationFrameBuilder builder(ds, *truth, options);
  double sum_true = 0, sum_off = 0;
  int count = 0;
  for (int f : {0, 3}) {
    const sq::FullBodyPose pose = gt.at(f).people.at(0).full_pose;
    int seen = 0;
    const adapt::AdaptationFrame frame = builder.Build(f, pose, true, &seen);
    EXPECT_EQ(frame.frame, f);
    ASSERT_EQ(static_cast<int>(frame.views.size()), ds.NumCameras());
    EXPECT_EQ(seen, ds.NumCameras());
    for (int c = 0; c < ds.NumCameras(); ++c) {
      const adapt::AdaptationView& v = frame.views[c];
      EXPECT_EQ(v.distance.camera, &ds.calibration().cameras[c]);
      EXPECT_EQ(v.distance.scale, 1.0);
      ASSERT_EQ(v.colour.size(), v.distance.dt.size());
      // (A1) x 255: the channels sum to about 255 where the colour is smooth.
      cv::Mat sum;
      cv::transform(v.colour, sum, cv::Matx13f(1, 1, 1));
      const double mean_sum = cv::mean(sum)[0];
      EXPECT_GT(mean_sum, 0.85 * 255);
      EXPECT_LT(mean_sum, 1.15 * 255);
    }
    sq::FullBodyPose off = pose;
    off[pi::kX] += 0.08;
    off[pi::kY] -= 0.05;
    const std::vector<double> d_true = RimDistances(*truth, pose, frame);
    const std::vector<double> d_off = RimDistances(*truth, off, frame);
    for (int c = 0; c < ds.NumCameras(); ++c) {
      std::printf("[ contour  ] frame %d camera %d: mean DT at the rim %.2f px (true pose), %.2f px (9 cm off)\n",
                  f, c, d_true[c], d_off[c]);
      sum_true += d_true[c];
      sum_off += d_off[c];
      ++count;
      // The subject's rendered surface deviates from its superquadrics by
      // about a centimetre (~1.5 px here), Canny edges are offset by up to
      // a pixel and texture edges lie inside the outline.
      EXPECT_LT(d_true[c], 3.0);
    }
  }
  EXPECT_LT(sum_true, 0.5 * sum_off);
}

TEST_F(AdaptationTest, TrueMasksAndScaledImages) {
  const Dataset& ds = *dataset_;
  const std::vector<FrameRecord> gt = ds.LoadGroundTruth();
  const sq::BodyShape truth = *SubjectShapeOfPerson(ds, 0);
  AdaptationFrameOptions options;
  options.use_true_masks = true;
  options.pixels_per_metre = 40;
  options.colour = false;
  const AdaptationFrameBuilder builder(ds, truth, options);
  const sq::FullBodyPose pose = gt.at(1).people.at(0).full_pose;
  const adapt::AdaptationFrame frame = builder.Build(1, pose);
  ASSERT_EQ(static_cast<int>(frame.views.size()), ds.NumCameras());
  const std::vector<double> d = RimDistances(truth, pose, frame);
  for (int c = 0; c < ds.NumCameras(); ++c) {
    EXPECT_TRUE(frame.views[c].colour.empty());
    EXPECT_NE(frame.views[c].distance.scale, 1.0);
    // In scaled pixels (~40 px/m: 1 px ~ 2.5 cm).
    EXPECT_LT(d[c], 1.5) << "camera " << c;
    EXPECT_GT(frame.views[c].outline.size(), 20u) << "camera " << c;
  }
  // The outline (E_o) is in the DT's index coordinates: at the true pose
  // the person's outline lies at the model's rim, 8 cm to the side it
  // does not.
  adapt::ShapeObjectiveOptions oo;
  oo.vertex_spacing = 0.03;
  oo.texture_weight = 0;
  oo.penalty_weight = 0;
  oo.outline_weight = 1;
  auto outline_term = [&](const sq::FullBodyPose& p) {
    std::vector<adapt::AdaptationFrame> frames{frame};
    frames[0].pose = p;
    adapt::ShapeObjective objective(frames, oo);
    adapt::ShapeObjectiveTerms terms;
    objective.EvaluateFull(objective.InitialParameters(truth), &terms);
    return terms.outline;
  };
  sq::FullBodyPose off = pose;
  off[pi::kX] += 0.08;
  const double at_truth = outline_term(pose), beside = outline_term(off);
  EXPECT_LT(at_truth, 1.5);
  EXPECT_GT(beside, 2 * at_truth);
  EXPECT_THROW(builder.Build(ds.info().num_frames, pose), std::invalid_argument);
}

TEST_F(AdaptationTest, PosesFileErrors) {
  const Dataset& ds = *dataset_;
  std::vector<FrameRecord> gt = ds.LoadGroundTruth();
  const sq::BodyShape shape = sq::BodyShape::Generic();
  using testing::RuntimeErrorOf;
  EXPECT_NE(RuntimeErrorOf([&] { ExtractPersonTrack(ds, {}, -1, shape, "p.jsonl"); }).find("p.jsonl"),
            std::string::npos);
  EXPECT_NE(RuntimeErrorOf([&] { ExtractPersonTrack(ds, gt, 4, shape, "p.jsonl"); }).find("person 4"),
            std::string::npos);
  std::vector<FrameRecord> outside = gt;
  outside.back().frame = 99;
  const std::string msg = RuntimeErrorOf([&] { ExtractPersonTrack(ds, outside, -1, shape, "p.jsonl"); });
  EXPECT_NE(msg.find("p.jsonl"), std::string::npos) << msg;
  EXPECT_NE(msg.find("frame 99"), std::string::npos) << msg;
  std::vector<FrameRecord> two = gt;
  PersonRecord other = two[0].people[0];
  other.id = 7;
  two[0].people.push_back(other);
  EXPECT_NE(RuntimeErrorOf([&] { ExtractPersonTrack(ds, two, -1, shape, "p.jsonl"); }).find("several people"),
            std::string::npos);
  EXPECT_EQ(ExtractPersonTrack(ds, two, 7, shape).frames, std::vector<int>{0});

  // Upper-body records get standing legs; full-body ones are kept.
  std::vector<FrameRecord> upper = gt;
  upper[2].people[0].pose_dim = sq::kUpperBodyPoseDim;
  const PersonTrack track = ExtractPersonTrack(ds, upper, -1, shape);
  ASSERT_EQ(track.frames.size(), gt.size());
  EXPECT_TRUE(track.standing_legs[2]);
  EXPECT_FALSE(track.standing_legs[1]);
  EXPECT_EQ(track.poses[1].vector(), gt[1].people[0].full_pose.vector());
  EXPECT_EQ(track.poses[2].vector(),
            StandingPose(shape, gt[2].people[0].full_pose.UpperBody()).vector());
}

TEST_F(AdaptationTest, AdaptDatasetShapeWithTrueShapePoses) {
  const Dataset& ds = *dataset_;
  const std::vector<FrameRecord> gt = ds.LoadGroundTruth();
  AdaptOptions options;
  options.selection.num_frames = 3;
  options.selection.iterations = 2000;
  options.shape.max_iterations = 120;
  const auto t0 = std::chrono::steady_clock::now();
  const AdaptResult r = AdaptDatasetShape(ds, gt, options);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(r.person_id, 0);
  EXPECT_EQ(r.candidate_frames.size(), gt.size());
  ASSERT_EQ(r.selected_frames.size(), 3u);
  ASSERT_EQ(r.poses.size(), 3u);
  EXPECT_EQ(r.upper_body_only, 0);
  for (std::size_t i = 0; i < r.selected_frames.size(); ++i) {
    EXPECT_EQ(r.selected_frames[i], r.candidate_frames[r.selection.selected[i]]);
    EXPECT_EQ(r.initial_poses[i].vector(), gt[r.selected_frames[i]].people[0].full_pose.vector());
  }
  EXPECT_TRUE(r.shape.IsValid());
  ASSERT_TRUE(r.vertex_error_before_cm.has_value());
  ASSERT_TRUE(r.vertex_error_after_cm.has_value());
  EXPECT_NEAR(*r.vertex_error_before_cm,
              100 * sq::ModelVertexError(sq::BodyShape::Generic(), *SubjectShapeOfPerson(ds, 0)), 1e-9);
  std::printf("[ adapt    ] frames");
  for (int f : r.selected_frames) std::printf(" %d", f);
  std::printf(": E_sel %.3f E_ccd %.3f mean E_s %.3f; objective %.3f -> %.3f (%d iterations); vertex error "
              "%.2f -> %.2f cm; %.1f s (observations %.1f, selection %.2f, fit %.1f)\n",
              r.selection.e_sel, r.selection.e_ccd, r.selection.mean_e_s, r.objective_before, r.objective_after,
              r.iterations, *r.vertex_error_before_cm, *r.vertex_error_after_cm, seconds, r.frames_seconds,
              r.selection_seconds, r.adaptation_seconds);
  EXPECT_TRUE(r.adapted);
  EXPECT_LT(r.objective_after, r.objective_before);
  EXPECT_LT(*r.vertex_error_after_cm, *r.vertex_error_before_cm);
}

TEST_F(AdaptationTest, TwinTestKeepsTruePosesAndTurnsTheirTwinsBack) {
  // From the ground truth the fit to the poses as given is the better one;
  // from the truth turned front to back (every frame), the fit to their
  // twins, i.e. back to the truth.
  const Dataset& ds = *dataset_;
  const std::vector<FrameRecord> gt = ds.LoadGroundTruth();
  const sq::BodyShape generic = sq::BodyShape::Generic();
  std::vector<FrameRecord> turned = gt;
  for (FrameRecord& r : turned)
    for (PersonRecord& p : r.people) p.full_pose = tracking::TurnedTwin(generic, p.full_pose);
  AdaptOptions options;
  options.selection.num_frames = 3;
  options.selection.iterations = 2000;
  options.shape.max_iterations = 120;
  options.twins = true;
  const AdaptResult from_truth = AdaptDatasetShape(ds, gt, options);
  const AdaptResult from_twins = AdaptDatasetShape(ds, turned, options);
  ASSERT_TRUE(from_truth.other_objective_after && from_twins.other_objective_after);
  std::printf("[ twins    ] from the truth: kept %.3f, turned %.3f; from the twins: kept %.3f, turned %.3f\n",
              from_truth.turned ? *from_truth.other_objective_after : from_truth.objective_after,
              from_truth.turned ? from_truth.objective_after : *from_truth.other_objective_after,
              from_twins.turned ? *from_twins.other_objective_after : from_twins.objective_after,
              from_twins.turned ? from_twins.objective_after : *from_twins.other_objective_after);
  EXPECT_FALSE(from_truth.turned);
  EXPECT_LT(from_truth.objective_after, *from_truth.other_objective_after);
  for (std::size_t i = 0; i < from_truth.selected_frames.size(); ++i)
    EXPECT_EQ(from_truth.initial_poses[i].vector(), gt[from_truth.selected_frames[i]].people[0].full_pose.vector());
  EXPECT_TRUE(from_twins.turned);
  EXPECT_LT(from_twins.objective_after, *from_twins.other_objective_after);
  ASSERT_EQ(from_twins.initial_poses.size(), from_twins.selected_frames.size());
  for (std::size_t i = 0; i < from_twins.selected_frames.size(); ++i) {
    const sq::FullBodyPose& truth = gt[from_twins.selected_frames[i]].people[0].full_pose;
    EXPECT_LT(sq::PoseDistance(sq::PoseBody(generic, from_twins.initial_poses[i]), sq::PoseBody(generic, truth)), 0.02)
        << "frame " << from_twins.selected_frames[i];
  }
  EXPECT_LT(*from_twins.vertex_error_after_cm, *from_twins.vertex_error_before_cm);
}

TEST_F(AdaptationTest, ObservationsAreBuiltOnceAndGiveTheSameAdaptation) {
  const Dataset& ds = *dataset_;
  const std::vector<FrameRecord> gt = ds.LoadGroundTruth();
  AdaptOptions options;
  options.selection.num_frames = 2;
  options.selection.iterations = 1000;
  options.shape.max_iterations = 40;
  const AdaptResult plain = AdaptDatasetShape(ds, gt, options);

  AdaptationObservations obs(ds, options.initial_shape, options.frames);
  const AdaptResult first = AdaptDatasetShape(obs, gt, options);
  const int n = static_cast<int>(gt.size());
  // Every candidate without colour, the selected ones again with colour.
  EXPECT_EQ(obs.builds(), n + 2);
  EXPECT_EQ(obs.hits(), 0);
  EXPECT_EQ(obs.size(), n + 2);
  const AdaptResult second = AdaptDatasetShape(obs, gt, options);
  EXPECT_EQ(obs.builds(), n + 2);
  EXPECT_EQ(obs.hits(), n + 2);
  for (const AdaptResult* r : {&first, &second}) {
    EXPECT_EQ(r->selected_frames, plain.selected_frames);
    EXPECT_EQ(r->shape.AsVector(), plain.shape.AsVector());
    EXPECT_EQ(r->objective_after, plain.objective_after);
  }

  // A cached frame is the built one (same images, not copies); another
  // pose of the same frame is built anew.
  const sq::FullBodyPose pose = gt[0].people[0].full_pose;
  int seen_a = 0, seen_b = -1;
  const adapt::AdaptationFrame a = obs.Get(0, pose, /*with_colour=*/false, &seen_a);
  const adapt::AdaptationFrame b = obs.Get(0, pose, /*with_colour=*/false, &seen_b);
  EXPECT_GT(seen_a, 0);
  EXPECT_EQ(seen_b, seen_a);
  ASSERT_FALSE(a.views.empty());
  EXPECT_EQ(a.views[0].distance.dt.data, b.views[0].distance.dt.data);
  sq::FullBodyPose moved = pose;
  moved[0] += 0.05;
  const int builds = obs.builds();
  const adapt::AdaptationFrame c = obs.Get(0, moved, /*with_colour=*/false);
  EXPECT_EQ(obs.builds(), builds + 1);
  EXPECT_EQ(c.pose.vector(), moved.vector());

  // Only what was used since the last DropUnused stays.
  obs.DropUnused();
  EXPECT_EQ(obs.size(), 1);
  obs.DropUnused();
  EXPECT_EQ(obs.size(), 0);

  AdaptOptions other = options;
  other.initial_shape[sq::PartType::kTorso].a1 *= 1.1;
  EXPECT_THROW(AdaptDatasetShape(obs, gt, other), std::invalid_argument);
}

TEST_F(AdaptationTest, OverlaysShowTheModelBeforeAndAfterOnEverySelectedFrame) {
  const Dataset& ds = *dataset_;
  const std::vector<FrameRecord> gt = ds.LoadGroundTruth();
  AdaptOptions options;
  options.selection.num_frames = 2;
  options.selection.iterations = 500;
  options.shape.max_iterations = 20;
  const AdaptResult r = AdaptDatasetShape(ds, gt, options);
  ASSERT_TRUE(r.adapted);
  testing::TempDir out;
  const std::vector<fs::path> files = WriteAdaptationOverlays(ds, r, out.path() / "overlays", 200);
  ASSERT_EQ(files.size(), r.selected_frames.size());
  const cv::Scalar adapted = OverlayColour(OverlaySource::kAdapted);
  const cv::Scalar before = OverlayColour(OverlaySource::kBeforeAdaptation);
  for (std::size_t i = 0; i < files.size(); ++i) {
    EXPECT_EQ(files[i].filename().string(), FrameFileName(r.selected_frames[i]));
    const cv::Mat img = cv::imread(files[i].string(), cv::IMREAD_COLOR);
    ASSERT_FALSE(img.empty()) << files[i];
    EXPECT_EQ(img.rows, 200 + 30);  // views cut to 200 rows under the title bar
    EXPECT_LT(img.cols, static_cast<int>(ds.calibration().cameras.size()) * 200);  // cut to the person
    // Both models' outlines are drawn (exact colours: outlines are set
    // pixel by pixel).
    auto count = [&](const cv::Scalar& colour) {
      cv::Mat mask;
      cv::inRange(img, colour, colour, mask);
      return cv::countNonZero(mask);
    };
    EXPECT_GT(count(adapted), 50) << files[i];
    EXPECT_GT(count(before), 50) << files[i];
  }
  // A layer whose models do not match its people is refused.
  OverlayLayer bad;
  bad.people.push_back(gt[0].people[0]);
  EXPECT_THROW(RenderOverlayLayers(ds, 0, {bad}), std::invalid_argument);
}

TEST_F(AdaptationTest, SelectionExperimentScoresTheChosenFramesByTheirPoseVertexError) {
  const Dataset& ds = *dataset_;
  const std::vector<FrameRecord> gt = ds.LoadGroundTruth();
  const std::optional<sq::BodyShape> subject = SubjectShapeOfPerson(ds, 0);
  ASSERT_TRUE(subject.has_value());
  const sq::BodyShape generic = sq::BodyShape::Generic();
  // Without noise the error of a frame is the generic model's misfit in the
  // true pose, computed here independently.
  std::map<int, double> misfit_cm;
  for (const FrameRecord& r : gt)
    misfit_cm[r.frame] = 100 * sq::PosedVertexError(generic, r.people.at(0).full_pose.UpperBody(), *subject,
                                                    r.people.at(0).full_pose.UpperBody());
  SelectionExperimentOptions options;
  options.out_dir = *root_ / "selection";
  options.held_out.datasets = {ds.dir()};
  options.trials = 2;
  options.adapt_frames = 3;
  options.position_sigma_m = 0;
  options.angle_sigma_deg = 0;
  const SelectionExperimentReport clean = RunSelectionExperiment(options);
  ASSERT_EQ(clean.candidate_frames, static_cast<int>(gt.size()));
  ASSERT_EQ(clean.trials.size(), 2u * options.methods.size());
  for (const SelectionTrial& t : clean.trials) {
    SCOPED_TRACE(std::string(adapt::Name(t.method)) + " trial " + std::to_string(t.trial));
    const std::size_t expected = t.method == adapt::FrameSelectionMethod::kNone ? gt.size() : 3u;
    ASSERT_EQ(t.frames.size(), expected);
    double sum = 0, all = 0;
    for (int f : t.frames) sum += misfit_cm.at(f);
    for (const auto& [f, e] : misfit_cm) all += e;
    EXPECT_NEAR(t.error_cm, sum / t.frames.size(), 1e-9);
    EXPECT_NEAR(t.all_frames_cm, all / misfit_cm.size(), 1e-9);
    EXPECT_GT(t.error_cm, 0.5) << "the subject is not the generic model";
    EXPECT_TRUE(std::is_sorted(t.frames.begin(), t.frames.end()));
    EXPECT_EQ(std::adjacent_find(t.frames.begin(), t.frames.end()), t.frames.end()) << "distinct frames";
  }
  // Noise raises every frame's error; the files hold every trial.
  options.position_sigma_m = 0.05;
  options.angle_sigma_deg = 10;
  options.methods = {adapt::FrameSelectionMethod::kNone};
  const SelectionExperimentReport noisy = RunSelectionExperiment(options);
  ASSERT_EQ(noisy.trials.size(), 2u);
  EXPECT_GT(noisy.trials[0].error_cm, clean.trials[0].all_frames_cm);
  std::ifstream csv(options.out_dir / "trials.csv");
  int lines = 0;
  for (std::string line; std::getline(csv, line);) ++lines;
  EXPECT_EQ(lines, 3);
  options.trials = 0;
  EXPECT_THROW(RunSelectionExperiment(options), std::invalid_argument);
}

TEST(BodyDimensions, TableHoldsEveryDimensionOfEveryShapeInCm) {
  sq::BodyShape longer = sq::BodyShape::Generic();
  longer[sq::PartType::kLowerArm].a3 += 0.01;  // lower arm length = 2 a3: +2 cm
  const std::string table = BodyDimensionsTable({{"generic", sq::BodyShape::Generic()}, {"longer", longer}});
  const adapt::AnthropometricVector g = adapt::AnthropometricDimensions(sq::BodyShape::Generic());
  for (int d = 0; d < adapt::kNumAnthropometricDims; ++d) {
    const std::string name(adapt::AnthropometricDimensionName(d));
    const std::size_t row = table.find("| " + name + " |");
    ASSERT_NE(row, std::string::npos) << name;
    const std::string line = table.substr(row, table.find('\n', row) - row);
    char expected[64];
    const double l = 100 * g[d] + (d == adapt::anthropometric_index::kLowerArmLength ? 2.0 : 0.0);
    std::snprintf(expected, sizeof expected, "| %.1f | %.1f |", 100 * g[d], l);
    EXPECT_NE(line.find(expected), std::string::npos) << line << " expected " << expected;
  }
  EXPECT_NE(table.find("| generic | longer |"), std::string::npos) << table;
}

}  // namespace
}  // namespace mvpose
