#include "mvpose/dataset.h"

#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "mvpose/sq/kinematics.h"
#include "test_utils.h"

namespace mvpose {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

using mvpose::testing::TempDir;
using mvpose::testing::ReadText;
using mvpose::testing::WriteText;

using mvpose::testing::RuntimeErrorOf;

// Two small cameras of the reference rig (39 x 29 px), to keep files tiny.
Calibration SmallCalibration() {
  Calibration c;
  const auto rig = sq::ReferenceRig();
  c.cameras = {rig[0].Scaled(0.05), rig[1].Scaled(0.05)};
  return c;
}

cv::Mat RandomImage(const sq::Camera& cam, std::mt19937& rng, int channels = 3) {
  cv::Mat image(cam.height(), cam.width(), CV_8UC(channels));
  std::uniform_int_distribution<int> u(0, 255);
  for (int y = 0; y < image.rows; ++y) {
    for (int x = 0; x < image.cols * channels; ++x)
      image.ptr<unsigned char>(y)[x] = static_cast<unsigned char>(u(rng));
  }
  return image;
}

bool SameImage(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0;
}

std::vector<FrameRecord> SomeGroundTruth(int first, int n) {
  const sq::BodyShape shape = sq::BodyShape::Generic();
  std::vector<FrameRecord> gt;
  for (int f = first; f < first + n; ++f) {
    const sq::FullBodyPose pose = sq::FullBodyPose::Canonical({0.1 * f, 0, 1.0});
    FrameRecord r;
    r.frame = f;
    r.people.push_back(PersonRecord::FromModel(0, pose, sq::PoseBody(shape, pose)));
    r.people.back().fit_residual = 0.004;
    gt.push_back(r);
  }
  return gt;
}

DatasetInfo SmallInfo(int first_frame, int num_frames) {
  DatasetInfo info;
  info.fps = 25;
  info.first_frame = first_frame;
  info.num_frames = num_frames;
  info.subjects = {{"subject0", 4.25, false}};
  info.generator = R"({"seed":7,"motion":"procedural"})";
  return info;
}

TEST(DatasetInfo, JsonRoundTrip) {
  DatasetInfo info = SmallInfo(5, 12);
  info.camera_names = {"cam0", "cam1"};
  info.subjects.push_back({"subject1", 0.0, false});
  const std::string text = DatasetInfoToJson(info);
  const auto j = nlohmann::json::parse(text);
  EXPECT_EQ(j["format"], "mvpose.dataset");
  EXPECT_EQ(j["units"], "m");
  EXPECT_EQ(j["generator"]["seed"], 7);  // stored as an object, not a string
  const DatasetInfo back = DatasetInfoFromJson(text, "dataset.json");
  EXPECT_EQ(back.format_version, 1);
  EXPECT_EQ(back.camera_names, info.camera_names);
  EXPECT_EQ(back.fps, 25.0);
  EXPECT_EQ(back.num_frames, 12);
  EXPECT_EQ(back.first_frame, 5);
  EXPECT_EQ(back.image_pattern, info.image_pattern);
  EXPECT_EQ(back.mask_pattern, info.mask_pattern);
  ASSERT_EQ(back.subjects.size(), 2u);
  EXPECT_EQ(back.subjects[0].id, "subject0");
  EXPECT_EQ(back.subjects[0].vertex_error_cm, 4.25);
  EXPECT_EQ(back.subjects[1].id, "subject1");
  EXPECT_EQ(nlohmann::json::parse(back.generator), nlohmann::json::parse(info.generator));
}

TEST(DatasetInfo, PatternExpansion) {
  EXPECT_EQ(DatasetInfo::ExpandPattern("{camera}/{frame}.png", "cam2", 42), "cam2/000042.png");
  EXPECT_EQ(DatasetInfo::ExpandPattern("img/{frame}_{camera}.jpg", "c", 123456),
            "img/123456_c.jpg");
}

TEST(DatasetInfo, InvalidFieldsAreNamed) {
  struct Case {
    const char* name;
    void (*edit)(DatasetInfo*);
    const char* expected;
  };
  const std::vector<Case> cases = {
      {"no cameras", [](DatasetInfo* i) { i->camera_names.clear(); }, "no cameras"},
      {"slash in camera", [](DatasetInfo* i) { i->camera_names[0] = "a/b"; },
       "camera name \"a/b\""},
      {"repeated camera", [](DatasetInfo* i) { i->camera_names[1] = "cam0"; }, "used twice"},
      {"fps", [](DatasetInfo* i) { i->fps = 0; }, "fps"},
      {"frames", [](DatasetInfo* i) { i->num_frames = -1; }, "num_frames"},
      {"no frame", [](DatasetInfo* i) { i->image_pattern = "{camera}/img.png"; }, "lacks {frame}"},
      {"no camera", [](DatasetInfo* i) { i->image_pattern = "{frame}.png"; }, "lacks {camera}"},
      {"parent", [](DatasetInfo* i) { i->image_pattern = "../{camera}/{frame}.png"; }, "\"..\""},
      {"absolute", [](DatasetInfo* i) { i->image_pattern = "/data/{camera}/{frame}.png"; },
       "relative"},
      {"extension", [](DatasetInfo* i) { i->image_pattern = "{camera}/{frame}.txt"; },
       "image extension"},
      {"lossy mask", [](DatasetInfo* i) { i->mask_pattern = "m/{camera}/{frame}.jpg"; },
       "lossless"},
      {"units", [](DatasetInfo* i) { i->units = "mm"; }, "units"},
      {"subject", [](DatasetInfo* i) { i->subjects[0].id = ""; }, "subject id"},
      {"vertex error", [](DatasetInfo* i) { i->subjects[0].vertex_error_cm = -1; },
       "vertex_error_cm"},
      {"generator", [](DatasetInfo* i) { i->generator = "{not json"; },
       "generator is not valid JSON"},
      {"plates", [](DatasetInfo* i) { i->background_frames = -1; }, "background_frames"},
      {"plate pattern", [](DatasetInfo* i) { i->background_pattern = "bg/{camera}.png"; },
       "background_pattern \"bg/{camera}.png\" lacks {frame}"},
      {"plate pattern clash", [](DatasetInfo* i) { i->background_pattern = i->image_pattern; },
       "background_pattern equals"},
  };
  for (const Case& c : cases) {
    DatasetInfo info = SmallInfo(0, 3);
    info.camera_names = {"cam0", "cam1"};
    std::string why;
    ASSERT_TRUE(info.IsValid(&why)) << why;
    c.edit(&info);
    EXPECT_FALSE(info.IsValid(&why)) << c.name;
    EXPECT_THAT(why, HasSubstr(c.expected)) << c.name;
  }
}

// Writes a complete 2-camera, 3-frame dataset with masks, ground truth and
// a subject shape; returns the images written.
std::vector<std::vector<cv::Mat>> WriteSmallDataset(const fs::path& dir, std::mt19937& rng) {
  const Calibration calib = SmallCalibration();
  DatasetWriter writer(dir, SmallInfo(5, 3), calib);
  std::vector<std::vector<cv::Mat>> images(2);
  for (int c = 0; c < 2; ++c) {
    for (int f = 5; f < 8; ++f) {
      images[c].push_back(RandomImage(calib.cameras[c], rng));
      writer.WriteImage(c, f, images[c].back());
      cv::Mat mask = cv::Mat::zeros(calib.cameras[c].height(), calib.cameras[c].width(), CV_8UC1);
      mask(cv::Rect(2, 3, 5 + f, 7)).setTo(255);
      writer.WriteMask(c, f, mask);
    }
  }
  sq::BodyShape shape = sq::BodyShape::Generic();
  shape[sq::PartType::kTorso].a1 *= 1.1;
  writer.WriteSubjectShape("subject0", shape);
  writer.WriteGroundTruth(SomeGroundTruth(5, 3));
  EXPECT_FALSE(fs::exists(dir / "dataset.json"));  // only Finish writes it
  writer.Finish();
  return images;
}

TEST(Dataset, WriteOpenRoundTrip) {
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  const auto images = WriteSmallDataset(dir.path(), rng);
  EXPECT_TRUE(fs::exists(dir.path() / "cam0" / "000005.png"));
  EXPECT_TRUE(fs::exists(dir.path() / "masks" / "cam1" / "000007.png"));

  const Dataset d = Dataset::Open(dir.path());
  EXPECT_EQ(d.NumCameras(), 2);
  EXPECT_EQ(d.info().camera_names, (std::vector<std::string>{d.calibration().cameras[0].name(),
                                                             d.calibration().cameras[1].name()}));
  EXPECT_EQ(d.info().first_frame, 5);
  EXPECT_EQ(d.info().num_frames, 3);
  EXPECT_EQ(d.info().fps, 25.0);
  ASSERT_EQ(d.info().subjects.size(), 1u);
  EXPECT_TRUE(d.info().subjects[0].has_shape);
  for (int c = 0; c < 2; ++c) {
    for (int f = 0; f < 3; ++f) {
      EXPECT_TRUE(SameImage(d.LoadImage(c, 5 + f), images[c][f]))
          << "camera " << c << " frame " << f;
    }
  }
  EXPECT_TRUE(d.HasMasks());
  const cv::Mat mask = d.LoadMask(1, 6);
  EXPECT_EQ(cv::countNonZero(mask), (5 + 6) * 7);
  ASSERT_TRUE(d.HasGroundTruth());
  const std::vector<FrameRecord> gt = d.LoadGroundTruth();
  ASSERT_EQ(gt.size(), 3u);
  EXPECT_EQ(gt[2].frame, 7);
  EXPECT_EQ(gt[2].people[0].locations, SomeGroundTruth(7, 1)[0].people[0].locations);
  EXPECT_EQ(gt[2].people[0].fit_residual, 0.004);
  const std::optional<sq::BodyShape> shape = d.LoadSubjectShape("subject0");
  ASSERT_TRUE(shape.has_value());
  EXPECT_NEAR((*shape)[sq::PartType::kTorso].a1,
              sq::BodyShape::Generic()[sq::PartType::kTorso].a1 * 1.1, 1e-15);
  EXPECT_FALSE(d.LoadSubjectShape("nobody").has_value());
  EXPECT_THAT(d.Summary(), HasSubstr("2 cameras, 3 frames (5..7) at 25.0 fps"));

  int last_done = -1, last_total = -1;
  const DatasetCheck check = CheckDataset(d, [&](int done, int total) {
    last_done = done;
    last_total = total;
  });
  EXPECT_TRUE(check.ok()) << check.problems[0];
  EXPECT_EQ(check.images_checked, 6);
  EXPECT_EQ(check.masks_checked, 6);
  EXPECT_EQ(check.ground_truth_frames, 3);
  EXPECT_EQ(last_done, 12);
  EXPECT_EQ(last_total, 12);

  EXPECT_THROW(d.LoadImage(2, 5), std::invalid_argument);
  EXPECT_THROW(d.LoadImage(0, 8), std::invalid_argument);
  EXPECT_THROW(d.LoadImage(0, 4), std::invalid_argument);
}

TEST(DatasetInfo, BackgroundPlatesAreOptionalInTheJson) {
  DatasetInfo info = SmallInfo(0, 4);
  info.camera_names = {"cam0", "cam1"};
  // Without plates dataset.json has no plate fields (older readers and
  // files are unaffected) and reads back with none.
  const std::string without = DatasetInfoToJson(info);
  EXPECT_THAT(without, ::testing::Not(HasSubstr("background")));
  EXPECT_EQ(DatasetInfoFromJson(without).background_frames, 0);
  info.background_frames = 6;
  info.background_pattern = "empty/{camera}_{frame}.png";
  const DatasetInfo back = DatasetInfoFromJson(DatasetInfoToJson(info));
  EXPECT_EQ(back.background_frames, 6);
  EXPECT_EQ(back.background_pattern, "empty/{camera}_{frame}.png");
  nlohmann::json j = nlohmann::json::parse(DatasetInfoToJson(info));
  j["background_frames"] = -2;
  EXPECT_THAT(RuntimeErrorOf([&] { DatasetInfoFromJson(j.dump(), "ds.json"); }),
              HasSubstr("ds.json: background_frames: expected an integer >= 0"));
  j["background_frames"] = "five";
  EXPECT_THAT(RuntimeErrorOf([&] { DatasetInfoFromJson(j.dump(), "ds.json"); }),
              HasSubstr("background_frames"));
}

// WriteSmallDataset plus 2 background plates per camera.
std::vector<std::vector<cv::Mat>> WriteDatasetWithPlates(const fs::path& dir, std::mt19937& rng) {
  const Calibration calib = SmallCalibration();
  DatasetInfo info = SmallInfo(5, 3);
  info.background_frames = 2;
  DatasetWriter writer(dir, info, calib);
  std::vector<std::vector<cv::Mat>> plates(2);
  for (int c = 0; c < 2; ++c) {
    for (int f = 5; f < 8; ++f) writer.WriteImage(c, f, RandomImage(calib.cameras[c], rng));
    for (int k = 0; k < 2; ++k) {
      plates[c].push_back(RandomImage(calib.cameras[c], rng));
      writer.WriteBackground(c, k, plates[c].back());
    }
  }
  writer.Finish();
  return plates;
}

TEST(Dataset, BackgroundPlatesRoundTrip) {
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  const auto plates = WriteDatasetWithPlates(dir.path(), rng);
  EXPECT_TRUE(fs::exists(dir.path() / "background" / "cam0" / "000001.png"));
  const Dataset d = Dataset::Open(dir.path());
  ASSERT_EQ(d.NumBackgroundFrames(), 2);
  EXPECT_EQ(d.BackgroundPath(1, 1), dir.path() / "background" / "cam1" / "000001.png");
  for (int c = 0; c < 2; ++c)
    for (int k = 0; k < 2; ++k) EXPECT_TRUE(SameImage(d.LoadBackground(c, k), plates[c][k]));
  const std::vector<cv::Mat> views = d.LoadBackgroundFrame(1);
  ASSERT_EQ(views.size(), 2u);
  EXPECT_TRUE(SameImage(views[1], plates[1][1]));
  EXPECT_EQ(d.LoadFrame(6).size(), 2u);
  EXPECT_THAT(d.Summary(), HasSubstr("background plates: 2 per camera"));
  EXPECT_THROW(d.LoadBackground(0, 2), std::invalid_argument);
  EXPECT_THROW(d.LoadBackground(0, -1), std::invalid_argument);
  EXPECT_THROW(d.LoadBackground(2, 0), std::invalid_argument);
  const DatasetCheck check = CheckDataset(d);
  EXPECT_TRUE(check.ok()) << (check.problems.empty() ? "" : check.problems[0]);
  EXPECT_EQ(check.backgrounds_checked, 4);
  EXPECT_EQ(check.images_checked, 6);
}

TEST(Dataset, DatasetWithoutPlatesStillOpens) {
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  WriteSmallDataset(dir.path(), rng);
  const Dataset d = Dataset::Open(dir.path());
  EXPECT_EQ(d.NumBackgroundFrames(), 0);
  try {
    d.LoadBackground(0, 0);
    ADD_FAILURE() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("background plate 0 out of range [0, 0)"));
  }
  EXPECT_THAT(d.Summary(), ::testing::Not(HasSubstr("background plates")));
  EXPECT_EQ(CheckDataset(d).backgrounds_checked, 0);
  // A dataset.json of an older writer (no plate fields at all) as well.
  nlohmann::json j = nlohmann::json::parse(ReadText(dir.path() / "dataset.json"));
  ASSERT_FALSE(j.contains("background_frames"));
  j.erase("first_frame");
  WriteText(dir.path() / "dataset.json", j.dump());
  EXPECT_EQ(Dataset::Open(dir.path()).NumBackgroundFrames(), 0);
}

TEST(Dataset, BadBackgroundPlatesAreNamed) {
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  WriteDatasetWithPlates(dir.path(), rng);
  const Dataset d = Dataset::Open(dir.path());
  const fs::path missing = dir.path() / "background" / "cam1" / "000000.png";
  const fs::path corrupt = dir.path() / "background" / "cam0" / "000001.png";
  fs::remove(missing);
  WriteText(corrupt, ReadText(corrupt).substr(0, 40));
  EXPECT_THAT(RuntimeErrorOf([&] { d.LoadBackground(1, 0); }),
              HasSubstr(missing.string() + ": background plate (camera " + d.info().camera_names[1] +
                        ", plate 0 of 2 declared in dataset.json) not found"));
  EXPECT_THAT(RuntimeErrorOf([&] { d.LoadBackground(0, 1); }),
              HasSubstr(corrupt.string() + ": cannot decode background plate"));
  EXPECT_THAT(RuntimeErrorOf([&] { d.LoadBackgroundFrame(0); }), HasSubstr(missing.string()));
  const DatasetCheck check = CheckDataset(d);
  ASSERT_EQ(check.problems.size(), 2u);
  EXPECT_THAT(check.problems[0], HasSubstr(corrupt.string()));
  EXPECT_THAT(check.problems[1], HasSubstr(missing.string()));
  EXPECT_EQ(check.backgrounds_checked, 2);
  EXPECT_EQ(check.images_checked, 6);
}

TEST(Dataset, FinishRefusesMissingPlates) {
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  const Calibration calib = SmallCalibration();
  DatasetInfo info = SmallInfo(0, 1);
  info.background_frames = 2;
  DatasetWriter writer(dir.path(), info, calib);
  for (int c = 0; c < 2; ++c) writer.WriteImage(c, 0, RandomImage(calib.cameras[c], rng));
  writer.WriteBackground(0, 0, RandomImage(calib.cameras[0], rng));
  writer.WriteBackground(0, 1, RandomImage(calib.cameras[0], rng));
  writer.WriteBackground(1, 1, RandomImage(calib.cameras[1], rng));
  EXPECT_THAT(RuntimeErrorOf([&] { writer.Finish(); }),
              HasSubstr("1 background plate(s) missing (background_frames = 2), first " +
                        (dir.path() / "background" / "cam1" / "000000.png").string()));
  EXPECT_FALSE(fs::exists(dir.path() / "dataset.json"));
  EXPECT_THROW(writer.WriteBackground(1, 2, RandomImage(calib.cameras[1], rng)), std::invalid_argument);
  EXPECT_THROW(writer.WriteBackground(1, 0, cv::Mat(3, 3, CV_8UC3)), std::invalid_argument);
  writer.WriteBackground(1, 0, RandomImage(calib.cameras[1], rng));
  writer.Finish();
  EXPECT_EQ(Dataset::Open(dir.path()).NumBackgroundFrames(), 2);
}

TEST(Dataset, BadImagesAreNamed) {
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  WriteSmallDataset(dir.path(), rng);
  const Dataset d = Dataset::Open(dir.path());
  const fs::path missing = dir.path() / "cam0" / "000006.png";
  const fs::path corrupt = dir.path() / "cam1" / "000005.png";
  const fs::path small = dir.path() / "cam1" / "000007.png";
  fs::remove(missing);
  const std::string png = ReadText(corrupt);
  WriteText(corrupt, png.substr(0, 40));  // a truncated PNG
  cv::imwrite(small.string(), cv::Mat(10, 20, CV_8UC3, cv::Scalar(1, 2, 3)));

  EXPECT_THAT(RuntimeErrorOf([&] { d.LoadImage(0, 6); }),
              HasSubstr(missing.string() + ": image (camera " + d.info().camera_names[0] +
                        ", frame 6) not found"));
  EXPECT_THAT(RuntimeErrorOf([&] { d.LoadImage(1, 5); }),
              HasSubstr(corrupt.string() + ": cannot decode image"));
  const sq::Camera& cam1 = d.calibration().cameras[1];
  EXPECT_THAT(
      RuntimeErrorOf([&] { d.LoadImage(1, 7); }),
      HasSubstr(small.string() + ": image (camera " + cam1.name() +
                ", frame 7) is 20x10 but the calibration of camera " + cam1.name() + " says " +
                std::to_string(cam1.width()) + "x" + std::to_string(cam1.height())));
  const DatasetCheck check = CheckDataset(d);
  EXPECT_FALSE(check.ok());
  ASSERT_EQ(check.problems.size(), 3u);
  EXPECT_EQ(check.images_checked, 3);
}

TEST(Dataset, FinishRefusesMissingImages) {
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  const Calibration calib = SmallCalibration();
  DatasetWriter writer(dir.path(), SmallInfo(0, 2), calib);
  writer.WriteImage(0, 0, RandomImage(calib.cameras[0], rng));
  writer.WriteImage(1, 0, RandomImage(calib.cameras[1], rng));
  writer.WriteImage(0, 1, RandomImage(calib.cameras[0], rng));
  EXPECT_THAT(RuntimeErrorOf([&] { writer.Finish(); }), HasSubstr("1 image(s) missing"));
  EXPECT_FALSE(fs::exists(dir.path() / "dataset.json"));
  EXPECT_THAT(RuntimeErrorOf([&] { Dataset::Open(dir.path()); }),
              HasSubstr("dataset.json: not found"));
  writer.WriteImage(1, 1, RandomImage(calib.cameras[1], rng));
  writer.Finish();
  EXPECT_EQ(Dataset::Open(dir.path()).info().num_frames, 2);
  // A new writer on the folder marks it incomplete until it finishes.
  DatasetWriter again(dir.path(), SmallInfo(0, 2), calib);
  EXPECT_FALSE(fs::exists(dir.path() / "dataset.json"));
}

TEST(Dataset, WriterChecksItsInput) {
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  const Calibration calib = SmallCalibration();
  DatasetInfo wrong_names = SmallInfo(0, 2);
  wrong_names.camera_names = {"a", "b"};
  EXPECT_THROW(DatasetWriter(dir.path(), wrong_names, calib), std::invalid_argument);
  DatasetInfo bad = SmallInfo(0, 2);
  bad.fps = -1;
  EXPECT_THROW(DatasetWriter(dir.path(), bad, calib), std::invalid_argument);

  DatasetWriter writer(dir.path(), SmallInfo(0, 2), calib);
  EXPECT_THROW(writer.WriteImage(0, 2, RandomImage(calib.cameras[0], rng)),
               std::invalid_argument);  // frame
  EXPECT_THROW(writer.WriteImage(2, 0, RandomImage(calib.cameras[0], rng)),
               std::invalid_argument);  // camera
  EXPECT_THROW(writer.WriteImage(0, 0, cv::Mat(5, 7, CV_8UC3, cv::Scalar::all(0))),
               std::invalid_argument);  // size
  cv::Mat float_image(calib.cameras[0].height(), calib.cameras[0].width(), CV_32FC3,
                      cv::Scalar(0.5));
  EXPECT_THROW(writer.WriteImage(0, 0, float_image), std::invalid_argument);
  EXPECT_THROW(writer.WriteMask(0, 0, RandomImage(calib.cameras[0], rng)),
               std::invalid_argument);  // 3 channels
  EXPECT_THROW(writer.WriteGroundTruth(SomeGroundTruth(1, 2)),
               std::invalid_argument);  // frame 2 outside
  EXPECT_THROW(writer.WriteSubjectShape("../x", sq::BodyShape::Generic()), std::invalid_argument);
  // Grey images are accepted and read back as BGR.
  cv::Mat grey = RandomImage(calib.cameras[0], rng, 1);
  writer.WriteImage(0, 0, grey);
}

TEST(Dataset, OpenReportsBadDescriptionFiles) {
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  WriteSmallDataset(dir.path(), rng);
  const fs::path info_path = dir.path() / "dataset.json";
  const std::string good = ReadText(info_path);

  WriteText(info_path, good.substr(0, good.size() / 2));
  EXPECT_THAT(RuntimeErrorOf([&] { Dataset::Open(dir.path()); }),
              HasSubstr(info_path.string() + ": JSON parse error"));

  nlohmann::json j = nlohmann::json::parse(good);
  j["num_frames"] = "three";
  WriteText(info_path, j.dump());
  EXPECT_THAT(RuntimeErrorOf([&] { Dataset::Open(dir.path()); }),
              HasSubstr(info_path.string() + ": num_frames: expected an integer >= 0"));

  j = nlohmann::json::parse(good);
  j["fps"] = nullptr;
  WriteText(info_path, j.dump());
  EXPECT_THAT(RuntimeErrorOf([&] { Dataset::Open(dir.path()); }),
              HasSubstr("fps: expected a finite number"));

  j = nlohmann::json::parse(good);
  j["cameras"] = {"cam0", "camX"};
  WriteText(info_path, j.dump());
  EXPECT_THAT(RuntimeErrorOf([&] { Dataset::Open(dir.path()); }), HasSubstr("differ from"));

  j = nlohmann::json::parse(good);
  j["image_pattern"] = "{camera}/img.png";
  WriteText(info_path, j.dump());
  EXPECT_THAT(RuntimeErrorOf([&] { Dataset::Open(dir.path()); }), HasSubstr("lacks {frame}"));

  WriteText(info_path, good);
  const fs::path calib_path = dir.path() / "calibration.json";
  WriteText(calib_path, ReadText(calib_path).substr(0, 100));
  EXPECT_THAT(RuntimeErrorOf([&] { Dataset::Open(dir.path()); }),
              HasSubstr(calib_path.string() + ": JSON parse error"));

  EXPECT_THAT(RuntimeErrorOf([&] { Dataset::Open(dir.path() / "nothing"); }),
              HasSubstr("dataset folder not found"));
}

TEST(Dataset, GroundTruthOutsideTheFramesIsRejected) {
  TempDir dir;
  std::mt19937 rng(testing::TestSeed());
  WriteSmallDataset(dir.path(), rng);
  WriteFrameRecords(dir.path() / "groundtruth.jsonl",
                    SomeGroundTruth(6, 3));  // frames 6..8, dataset 5..7
  const Dataset d = Dataset::Open(dir.path());
  EXPECT_THAT(RuntimeErrorOf([&] { d.LoadGroundTruth(); }),
              HasSubstr("frame 8 lies outside the dataset's frames [5, 8)"));
}

}  // namespace
}  // namespace mvpose
