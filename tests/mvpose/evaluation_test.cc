#include "mvpose/evaluation.h"

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>
#include <nlohmann/json.hpp>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "mvpose/dataset.h"
#include "mvpose/sq/kinematics.h"
#include "test_utils.h"

namespace mvpose {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

// Errors are computed from differences of numbers of order 1 m, so 1e-9 cm
// is far above rounding and far below any real mistake.
constexpr double kTolCm = 1e-9;

using mvpose::testing::TempDir;

// Ground truth: `n` frames from 0, one person per entry of `positions`
// (torso positions, ids 0, 1, ...), in varied poses.
std::vector<FrameRecord> GroundTruth(int n, const std::vector<Eigen::Vector3d>& positions,
                                     std::mt19937& rng) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  std::uniform_real_distribution<double> angle(-0.5, 0.5);
  std::vector<FrameRecord> gt;
  for (int f = 0; f < n; ++f) {
    FrameRecord r;
    r.frame = f;
    for (size_t k = 0; k < positions.size(); ++k) {
      sq::FullBodyPose pose =
          sq::FullBodyPose::Canonical(positions[k] + Eigen::Vector3d(0.02 * f, 0, 0));
      for (int i = 3; i < sq::kUpperBodyPoseDim; ++i) pose[i] += angle(rng);
      r.people.push_back(
          PersonRecord::FromModel(static_cast<int>(k), pose, sq::PoseBody(shape, pose)));
    }
    gt.push_back(r);
  }
  return gt;
}

// Every location of every person moved by `offset(location)`.
template <typename F>
std::vector<FrameRecord> Shifted(std::vector<FrameRecord> records, F&& offset) {
  for (FrameRecord& r : records) {
    for (PersonRecord& p : r.people) {
      for (int l = 0; l < sq::kNumLocations; ++l) p.locations[l] += offset(l);
      p.position = p.LocationOf(sq::Location::kTorsoCentre);
    }
  }
  return records;
}

TEST(Evaluation, KnownOffsetOf5cm) {
  std::mt19937 rng(testing::TestSeed());
  const auto gt = GroundTruth(20, {{0, 0, 1}}, rng);
  // A different direction for every location, each of norm 5 cm.
  std::normal_distribution<double> n(0, 1);
  std::array<Eigen::Vector3d, sq::kNumLocations> dirs;
  for (auto& d : dirs) d = Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized() * 0.05;
  const auto est = Shifted(gt, [&](int l) { return dirs[l]; });
  const EvaluationResult r = Evaluate(est, gt);
  EXPECT_NEAR(r.mean_cm, 5.0, kTolCm);
  EXPECT_NEAR(r.std_cm, 0.0, kTolCm);
  for (int l = 0; l < sq::kNumLocations; ++l) {
    EXPECT_NEAR(r.per_location_cm[l], 5.0, kTolCm) << l;
    EXPECT_NEAR(r.per_location_std_cm[l], 0.0, kTolCm) << l;
  }
  EXPECT_EQ(r.frames, 20);
  EXPECT_EQ(r.matched, 20);
  EXPECT_EQ(r.missing, 0);
  EXPECT_EQ(r.missing_frames, 0);
  EXPECT_EQ(r.false_positives, 0);
  EXPECT_DOUBLE_EQ(r.correct_fraction, 1.0);
  ASSERT_EQ(r.per_frame_cm.size(), 20u);
  for (double e : r.per_frame_cm) EXPECT_NEAR(e, 5.0, kTolCm);
  ASSERT_EQ(r.per_person.size(), 1u);
  EXPECT_NEAR(r.per_person[0].errors.mean_cm, 5.0, kTolCm);
  // The same offset reversed (estimate and truth swapped) gives the same.
  EXPECT_NEAR(Evaluate(gt, est).mean_cm, 5.0, kTolCm);
  // Identical records: zero.
  EXPECT_NEAR(Evaluate(gt, gt).mean_cm, 0.0, kTolCm);
}

TEST(Evaluation, PoseErrorIsTheMeanOverLocations) {
  std::mt19937 rng(testing::TestSeed());
  const auto gt = GroundTruth(5, {{0, 0, 1}}, rng);
  const int wrist = static_cast<int>(sq::Location::kLeftWrist);
  const auto est = Shifted(gt, [&](int l) {
    return l == wrist ? Eigen::Vector3d(0, 0, 0.08) : Eigen::Vector3d::Zero();
  });
  const EvaluationResult r = Evaluate(est, gt);
  EXPECT_NEAR(r.mean_cm, 1.0, kTolCm);  // (Q10): 8 cm / 8 locations
  for (int l = 0; l < sq::kNumLocations; ++l)
    EXPECT_NEAR(r.per_location_cm[l], l == wrist ? 8.0 : 0.0, kTolCm) << l;
}

TEST(Evaluation, MissingFramesAreCountedNotAveraged) {
  std::mt19937 rng(testing::TestSeed());
  const auto gt = GroundTruth(20, {{0, 0, 1}}, rng);
  auto est = Shifted(gt, [](int) { return Eigen::Vector3d(0.03, 0.04, 0); });
  est.erase(est.begin() + 10, est.begin() + 13);  // frames 10, 11, 12: no record
  est[0].people.clear();                          // frame 0: a record without people
  // Frame 5: the estimate is 2 m away, beyond the match radius.
  for (auto& l : est[5].people[0].locations) l += Eigen::Vector3d(2.0, 0, 0);
  const EvaluationResult r = Evaluate(est, gt);
  EXPECT_EQ(r.frames, 20);
  EXPECT_EQ(r.missing, 5);
  EXPECT_EQ(r.missing_frames, 5);
  EXPECT_EQ(r.matched, 15);
  EXPECT_EQ(r.false_positives, 1);
  EXPECT_NEAR(r.mean_cm, 5.0, kTolCm);
  EXPECT_TRUE(std::isnan(r.per_frame_cm[0]));
  EXPECT_TRUE(std::isnan(r.per_frame_cm[11]));
  EXPECT_NEAR(r.per_frame_cm[13], 5.0, kTolCm);
  EXPECT_EQ(r.per_person[0].missing, 5);
  // A larger radius matches the far estimate of frame 5 (2 m + 5 cm error).
  EvaluationOptions wide;
  wide.match_radius_m = 3.0;
  const EvaluationResult w = Evaluate(est, gt, wide);
  EXPECT_EQ(w.missing, 4);
  EXPECT_EQ(w.matched, 16);
  EXPECT_GT(w.mean_cm, 15.0);
}

TEST(Evaluation, MatchesByTorsoDistanceNotByOrderOrId) {
  std::mt19937 rng(testing::TestSeed());
  // 0.6 m apart, so that both wrong pairings also lie within the 1 m match
  // radius and only the distance order tells them apart.
  const auto gt = GroundTruth(10, {{0, 0, 1}, {0, 0.6, 1}}, rng);
  // Person 0 off by 1 cm, person 1 by 3 cm; listed in reverse order with
  // the recogniser's own ids.
  std::vector<FrameRecord> est = gt;
  for (FrameRecord& r : est) {
    for (auto& l : r.people[0].locations) l += Eigen::Vector3d(0, 0, 0.01);
    for (auto& l : r.people[1].locations) l += Eigen::Vector3d(0.03, 0, 0);
    std::swap(r.people[0], r.people[1]);
    r.people[0].id = 7;
    r.people[1].id = 3;
  }
  const EvaluationResult r = Evaluate(est, gt);
  EXPECT_EQ(r.matched, 20);
  EXPECT_EQ(r.missing, 0);
  EXPECT_NEAR(r.mean_cm, 2.0, kTolCm);
  EXPECT_NEAR(r.std_cm, 1.0, kTolCm);  // population std of {1, 3}
  ASSERT_EQ(r.per_person.size(), 2u);
  EXPECT_EQ(r.per_person[0].id, 0);
  EXPECT_NEAR(r.per_person[0].errors.mean_cm, 1.0, kTolCm);
  EXPECT_EQ(r.per_person[1].id, 1);
  EXPECT_NEAR(r.per_person[1].errors.mean_cm, 3.0, kTolCm);
  EXPECT_EQ(r.per_person[1].frames, 10);
}

TEST(Evaluation, CorrectFractionAndStd) {
  std::mt19937 rng(testing::TestSeed());
  const auto gt = GroundTruth(10, {{0, 0, 1}}, rng);
  auto est = gt;
  for (int f = 0; f < 10; ++f) {
    const double d = f < 5 ? 0.05 : 0.15;
    for (auto& l : est[f].people[0].locations) l += Eigen::Vector3d(0, d, 0);
  }
  const EvaluationResult r = Evaluate(est, gt);
  EXPECT_NEAR(r.mean_cm, 10.0, kTolCm);
  EXPECT_NEAR(r.std_cm, 5.0, kTolCm);
  EXPECT_DOUBLE_EQ(r.correct_fraction, 0.5);
}

TEST(Evaluation, TurnedFractionCountsShoulderLinesMoreThan90DegreesOff) {
  std::mt19937 rng(testing::TestSeed());
  const auto gt = GroundTruth(8, {{0, 0, 1}}, rng);
  auto est = gt;
  // Frames 0-2: turned by 180, 120 and 100 degrees about the torso's
  // vertical; frame 3 by 80; the rest as the truth.
  const double turn_deg[] = {180, 120, 100, 80};
  for (int f = 0; f < 4; ++f) {
    PersonRecord& p = est[f].people[0];
    const Eigen::Vector3d c = p.LocationOf(sq::Location::kTorsoCentre);
    const Eigen::AngleAxisd r(turn_deg[f] * M_PI / 180, Eigen::Vector3d::UnitZ());
    for (auto& l : p.locations) l = c + r * (l - c);
  }
  const EvaluationResult r = Evaluate(est, gt);
  EXPECT_DOUBLE_EQ(r.turned_fraction, 3.0 / 8.0);
  EXPECT_DOUBLE_EQ(Evaluate(gt, gt).turned_fraction, 0.0);
  EXPECT_TRUE(std::isnan(Evaluate({}, gt).turned_fraction));
  const auto j = nlohmann::json::parse(r.ToJson());
  EXPECT_DOUBLE_EQ(j["turned_fraction"].get<double>(), 3.0 / 8.0);
  EXPECT_THAT(r.ToTable(), HasSubstr("turned front/back (shoulder line > 90 deg off): 37.5 %"));
}

TEST(Evaluation, ExtraFramesAndBadInput) {
  std::mt19937 rng(testing::TestSeed());
  const auto gt = GroundTruth(4, {{0, 0, 1}}, rng);
  auto est = gt;
  FrameRecord extra = gt[0];
  extra.frame = 99;
  est.push_back(extra);
  EXPECT_EQ(Evaluate(est, gt).extra_frames, 1);
  est.push_back(gt[1]);  // frame 1 twice
  EXPECT_THROW(Evaluate(est, gt), std::invalid_argument);
  EvaluationOptions bad;
  bad.match_radius_m = 0;
  EXPECT_THROW(Evaluate(gt, gt, bad), std::invalid_argument);
}

TEST(Evaluation, JsonAndTable) {
  std::mt19937 rng(testing::TestSeed());
  const auto gt = GroundTruth(4, {{0, 0, 1}}, rng);
  // Location l off by (l + 1) cm, so the table's column order shows.
  const auto est = Shifted(gt, [](int l) { return Eigen::Vector3d(0.01 * (l + 1), 0, 0); });
  const EvaluationResult r = Evaluate(est, gt);
  const auto j = nlohmann::json::parse(r.ToJson());
  EXPECT_NEAR(j["mean_cm"].get<double>(), 4.5, kTolCm);
  EXPECT_NEAR(j["std_cm"].get<double>(), 0.0, kTolCm);
  EXPECT_NEAR(j["per_location_cm"]["torso"].get<double>(), 1.0, kTolCm);
  EXPECT_NEAR(j["per_location_cm"]["right_wrist"].get<double>(), 8.0, kTolCm);
  EXPECT_EQ(j["frames"], 4);
  EXPECT_EQ(j["missing"], 0);
  EXPECT_EQ(j["per_frame"].size(), 4u);
  // Table 4.2 order: torso, head, r.sh, r.elb, r.wrist, l.sh, l.elb, l.wrist.
  const std::string table = r.ToTable();
  EXPECT_THAT(table,
              HasSubstr("| | torso | head | r.sh | r.elb | r.wrist | l.sh | l.elb | l.wrist |"));
  EXPECT_THAT(table, HasSubstr("| all | 1.0/0.0 | 2.0/0.0 | 6.0/0.0 | 7.0/0.0 | 8.0/0.0 | 3.0/0.0 "
                               "| 4.0/0.0 | 5.0/0.0 |"));
  EXPECT_THAT(table, HasSubstr("4.5 (0.0) cm"));

  // Nothing matched: the statistics are NaN, written as null.
  const EvaluationResult none = Evaluate({}, gt);
  EXPECT_EQ(none.missing, 4);
  EXPECT_TRUE(std::isnan(none.mean_cm));
  const auto jn = nlohmann::json::parse(none.ToJson());
  EXPECT_TRUE(jn["mean_cm"].is_null());
  EXPECT_TRUE(jn["per_location_cm"]["head"].is_null());
  EXPECT_THAT(none.ToTable(), HasSubstr("n/a"));
}

// A dataset folder with tiny images and the given ground truth.
void WriteDataset(const fs::path& dir, const std::vector<FrameRecord>& gt) {
  Calibration calib;
  calib.cameras = {sq::ReferenceRig()[0].Scaled(0.02), sq::ReferenceRig()[1].Scaled(0.02)};
  DatasetInfo info;
  info.num_frames = static_cast<int>(gt.size());
  DatasetWriter writer(dir, info, calib);
  for (int c = 0; c < 2; ++c) {
    for (int f = 0; f < info.num_frames; ++f) {
      writer.WriteImage(c, f,
                        cv::Mat(calib.cameras[c].height(), calib.cameras[c].width(), CV_8UC3,
                                cv::Scalar(f, c, 9)));
    }
  }
  writer.WriteGroundTruth(gt);
  writer.Finish();
}

TEST(Evaluation, EvaluateDatasetReadsTheFiles) {
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  const auto gt = GroundTruth(6, {{0, 0, 1}}, rng);
  WriteDataset(dir.path() / "ds", gt);
  WriteFrameRecords(dir.path() / "poses.jsonl",
                    Shifted(gt, [](int) { return Eigen::Vector3d(0, 0, -0.05); }));
  const EvaluationResult r = EvaluateDataset(dir.path() / "poses.jsonl", dir.path() / "ds");
  EXPECT_NEAR(r.mean_cm, 5.0, kTolCm);
  EXPECT_EQ(r.frames, 6);
  fs::remove(dir.path() / "ds" / "groundtruth.jsonl");
  EXPECT_THROW(EvaluateDataset(dir.path() / "poses.jsonl", dir.path() / "ds"), std::runtime_error);
}

// The installed layout of the build tree: tests/mvpose/<test> and cli/mvpose.
fs::path CliPath() {
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return {};
  return self.parent_path().parent_path().parent_path() / "cli" / "mvpose";
}

std::string RunCommand(const std::string& command, int* status) {
  std::string out;
  FILE* pipe = ::popen(command.c_str(), "r");
  if (pipe == nullptr) return out;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof(buf), pipe)) > 0) out.append(buf, n);
  *status = ::pclose(pipe);
  return out;
}

TEST(Evaluation, CliJsonOutputParses) {
  const fs::path cli = CliPath();
  if (cli.empty() || !fs::exists(cli)) GTEST_SKIP() << "mvpose program not built (" << cli << ")";
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  const auto gt = GroundTruth(6, {{0, 0, 1}}, rng);
  WriteDataset(dir.path() / "ds", gt);
  auto est = Shifted(gt, [](int) { return Eigen::Vector3d(0.05, 0, 0); });
  est.erase(est.begin() + 2);
  WriteFrameRecords(dir.path() / "poses.jsonl", est);
  int status = -1;
  const std::string out =
      RunCommand(cli.string() + " eval " + (dir.path() / "poses.jsonl").string() + " --dataset " +
                     (dir.path() / "ds").string() + " --json 2>/dev/null",
                 &status);
  ASSERT_EQ(status, 0) << out;
  nlohmann::json j;
  ASSERT_NO_THROW(j = nlohmann::json::parse(out)) << out;
  EXPECT_NEAR(j["mean_cm"].get<double>(), 5.0, kTolCm);
  EXPECT_NEAR(j["std_cm"].get<double>(), 0.0, kTolCm);
  EXPECT_EQ(j["frames"], 6);
  EXPECT_EQ(j["missing"], 1);
  EXPECT_TRUE(j["per_location_cm"].contains("left_elbow"));
  // The table form mentions the same numbers.
  const std::string table =
      RunCommand(cli.string() + " eval " + (dir.path() / "poses.jsonl").string() + " --dataset " +
                     (dir.path() / "ds").string() + " 2>/dev/null",
                 &status);
  EXPECT_EQ(status, 0);
  EXPECT_THAT(table, HasSubstr("5.0 (0.0) cm"));
  // A bad poses file fails with a message and a nonzero status.
  const std::string err =
      RunCommand(cli.string() + " eval " + (dir.path() / "missing.jsonl").string() + " --dataset " +
                     (dir.path() / "ds").string() + " 2>&1",
                 &status);
  EXPECT_NE(status, 0);
  EXPECT_THAT(err, HasSubstr("missing.jsonl"));
}

}  // namespace
}  // namespace mvpose
