#include "mvpose/dataset_import.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "mvpose/dataset.h"
#include "test_utils.h"

namespace mvpose {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

using mvpose::testing::TempDir;

using mvpose::testing::RuntimeErrorOf;

constexpr int kWidth = 32;
constexpr int kHeight = 24;

sq::Camera SmallCamera(const std::string& name, double x, int width = kWidth,
                       int height = kHeight) {
  Eigen::Matrix3d K;
  K << 30, 0, width / 2.0, 0, 30, height / 2.0, 0, 0, 1;
  return sq::Camera(name, width, height, K, Eigen::Matrix3d::Identity(), Eigen::Vector3d(x, 0, 0));
}

fs::path WriteJsonCalibration(const fs::path& dir, int cameras, int width = kWidth,
                              int height = kHeight) {
  Calibration c;
  for (int i = 0; i < cameras; ++i)
    c.cameras.push_back(SmallCamera("view" + std::to_string(i), i, width, height));
  const fs::path path = dir / "calib.json";
  WriteCalibration(path, c);
  return path;
}

// Frame k of an input is uniformly grey with value Level(k).
int Level(int k) { return 10 + 9 * k; }

// Image files named prefix<k><suffix>, unpadded, so that plain string
// order would differ from frame order.
fs::path WriteImageFolder(const fs::path& dir, int n, const std::string& ext = ".png",
                          int width = kWidth, int height = kHeight) {
  fs::create_directories(dir);
  for (int k = 0; k < n; ++k) {
    const cv::Mat image(height, width, CV_8UC3, cv::Scalar::all(Level(k)));
    cv::imwrite((dir / ("frame" + std::to_string(k + 1) + ext)).string(), image);
  }
  std::ofstream(dir / "notes.txt") << "not an image";
  return dir;
}

TEST(DatasetImport, ImageFoldersInNaturalOrder) {
  TempDir tmp;
  const fs::path calib = WriteJsonCalibration(tmp.path(), 2);
  DatasetImportOptions options;
  options.calibration_files = {calib};
  options.inputs = {WriteImageFolder(tmp.path() / "a", 12), WriteImageFolder(tmp.path() / "b", 12)};
  options.out_dir = tmp.path() / "ds";
  int last_done = 0, last_total = 0;
  const DatasetImportSummary summary = ImportDataset(options, [&](int done, int total) {
    last_done = done;
    last_total = total;
  });
  EXPECT_EQ(summary.num_frames, 12);
  EXPECT_EQ(summary.fps, 20.0);
  EXPECT_EQ(last_done, 12);
  EXPECT_EQ(last_total, 12);
  EXPECT_THAT(summary.Report(), HasSubstr("imported 12 frames of 2 cameras"));

  const Dataset d = Dataset::Open(options.out_dir);
  EXPECT_EQ(d.info().camera_names, (std::vector<std::string>{"view0", "view1"}));
  EXPECT_EQ(d.info().num_frames, 12);
  EXPECT_TRUE(fs::exists(options.out_dir / "view1" / "000011.png"));
  for (int c = 0; c < 2; ++c) {
    for (int k = 0; k < 12; ++k) {
      const cv::Mat image = d.LoadImage(c, k);
      EXPECT_EQ(image.at<cv::Vec3b>(5, 7)[1], Level(k)) << "camera " << c << " frame " << k;
    }
  }
  EXPECT_TRUE(CheckDataset(d).ok());
}

TEST(DatasetImport, FrameCountMismatch) {
  TempDir tmp;
  const fs::path calib = WriteJsonCalibration(tmp.path(), 2);
  DatasetImportOptions options;
  options.calibration_files = {calib};
  options.inputs = {WriteImageFolder(tmp.path() / "a", 5), WriteImageFolder(tmp.path() / "b", 4)};
  options.out_dir = tmp.path() / "ds";
  const std::string msg = RuntimeErrorOf([&] { ImportDataset(options); });
  EXPECT_THAT(msg, HasSubstr("different frame counts"));
  EXPECT_THAT(msg, HasSubstr((tmp.path() / "a").string() + ": 5"));
  EXPECT_THAT(msg, HasSubstr((tmp.path() / "b").string() + ": 4"));
  EXPECT_THAT(msg, HasSubstr("--frames N (N <= 4)"));
  EXPECT_FALSE(fs::exists(options.out_dir / "dataset.json"));

  options.frames = 5;
  EXPECT_THAT(RuntimeErrorOf([&] { ImportDataset(options); }), HasSubstr("--frames 5 exceeds"));
  options.frames = 4;
  EXPECT_EQ(ImportDataset(options).num_frames, 4);
  EXPECT_EQ(Dataset::Open(options.out_dir).info().num_frames, 4);
}

TEST(DatasetImport, CalibrationMustFitTheInputs) {
  TempDir tmp;
  DatasetImportOptions options;
  options.inputs = {WriteImageFolder(tmp.path() / "a", 3), WriteImageFolder(tmp.path() / "b", 3)};
  options.out_dir = tmp.path() / "ds";
  options.calibration_files = {WriteJsonCalibration(tmp.path(), 3)};
  EXPECT_THAT(
      RuntimeErrorOf([&] { ImportDataset(options); }),
      HasSubstr("the calibration has 3 cameras (view0, view1, view2) but 2 inputs were given"));
  options.calibration_files = {WriteJsonCalibration(tmp.path(), 2, 40, 30)};
  EXPECT_THAT(RuntimeErrorOf([&] { ImportDataset(options); }),
              HasSubstr((tmp.path() / "a").string() +
                        ": images are 32x24 but camera view0 is calibrated for 40x30"));
  EXPECT_FALSE(fs::exists(options.out_dir / "dataset.json"));
  // An image of another size later in the sequence.
  options.calibration_files = {WriteJsonCalibration(tmp.path(), 2)};
  cv::imwrite((tmp.path() / "b" / "frame2.png").string(),
              cv::Mat(10, 10, CV_8UC3, cv::Scalar::all(0)));
  EXPECT_THAT(RuntimeErrorOf([&] { ImportDataset(options); }),
              HasSubstr((tmp.path() / "b" / "frame2.png").string() +
                        ": image is 10x10 but camera view1 is 32x24"));
  EXPECT_FALSE(fs::exists(options.out_dir / "dataset.json"));
}

TEST(DatasetImport, OpenCvCalibrationTakesTheSizeFromTheImages) {
  TempDir tmp;
  // An OpenCV file without image_width / image_height.
  const fs::path calib = tmp.path() / "rig.yml";
  {
    cv::FileStorage fs(calib.string(), cv::FileStorage::WRITE);
    for (int i = 0; i < 2; ++i) {
      fs.startWriteStruct("cam" + std::to_string(i), cv::FileNode::MAP);
      fs << "K" << (cv::Mat_<double>(3, 3) << 30, 0, 16, 0, 30, 12, 0, 0, 1);
      fs << "dist" << (cv::Mat_<double>(1, 5) << 0.1, 0, 0, 0, 0);
      fs << "rvec" << (cv::Mat_<double>(3, 1) << 0, 0.1 * i, 0);
      fs << "tvec" << (cv::Mat_<double>(3, 1) << -100.0 * i, 0, 0);
      fs.endWriteStruct();
    }
  }
  DatasetImportOptions options;
  options.calibration_files = {calib};
  options.calibration_units_in_metres = 0.001;
  options.inputs = {WriteImageFolder(tmp.path() / "a", 2),
                    WriteImageFolder(tmp.path() / "b", 2, ".jpg")};
  options.out_dir = tmp.path() / "ds";
  options.fps = 12.5;
  ImportDataset(options);
  const Dataset d = Dataset::Open(options.out_dir);
  EXPECT_EQ(d.info().fps, 12.5);
  ASSERT_EQ(d.NumCameras(), 2);
  EXPECT_EQ(d.calibration().cameras[1].name(), "cam1");
  EXPECT_EQ(d.calibration().cameras[1].width(), kWidth);
  EXPECT_EQ(d.calibration().cameras[1].height(), kHeight);
  // C = -R^T t with t = (-0.1 m, 0, 0) and R a small rotation about y.
  const double a = 0.1;
  EXPECT_NEAR(d.calibration().cameras[1].center().x(), 0.1 * std::cos(a), 1e-12);
  EXPECT_NEAR(d.calibration().cameras[1].center().z(), 0.1 * std::sin(a), 1e-12);
  // A given --size that disagrees with the images is reported.
  options.image_size = std::array<int, 2>{64, 48};
  options.overwrite = true;
  EXPECT_THAT(RuntimeErrorOf([&] { ImportDataset(options); }),
              HasSubstr("images are 32x24 but camera cam0 is calibrated for 64x48"));
}

TEST(DatasetImport, VideoInput) {
  TempDir tmp;
  const fs::path video = tmp.path() / "cam0.avi";
  {
    cv::VideoWriter writer(video.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 15.0,
                           cv::Size(kWidth, kHeight));
    if (!writer.isOpened()) GTEST_SKIP() << "no MJPG AVI writer in this OpenCV build";
    for (int k = 0; k < 9; ++k)
      writer.write(cv::Mat(kHeight, kWidth, CV_8UC3, cv::Scalar::all(Level(k))));
  }
  EXPECT_EQ(CountInputFrames(video), 9);
  DatasetImportOptions options;
  options.calibration_files = {WriteJsonCalibration(tmp.path(), 2)};
  options.inputs = {video, WriteImageFolder(tmp.path() / "b", 9)};
  options.out_dir = tmp.path() / "ds";
  const DatasetImportSummary summary = ImportDataset(options);
  EXPECT_EQ(summary.num_frames, 9);
  EXPECT_DOUBLE_EQ(summary.fps, 15.0);  // from the video
  EXPECT_EQ(summary.input_kinds[0], "video " + video.string());
  const Dataset d = Dataset::Open(options.out_dir);
  for (int k = 0; k < 9; ++k) {
    // JPEG-compressed frames: uniform grey survives to within a few levels.
    EXPECT_NEAR(cv::mean(d.LoadImage(0, k))[0], Level(k), 3.0) << "frame " << k;
  }
  // A folder with fewer frames than the video.
  options.inputs[1] = WriteImageFolder(tmp.path() / "c", 7);
  options.overwrite = true;
  EXPECT_THAT(RuntimeErrorOf([&] { ImportDataset(options); }), HasSubstr(video.string() + ": 9"));
}

TEST(DatasetImport, FailedImportLeavesNoDatasetJson) {
  TempDir tmp;
  DatasetImportOptions options;
  options.calibration_files = {WriteJsonCalibration(tmp.path(), 2)};
  options.inputs = {WriteImageFolder(tmp.path() / "a", 6), WriteImageFolder(tmp.path() / "b", 6)};
  options.out_dir = tmp.path() / "ds";
  ImportDataset(options);
  ASSERT_TRUE(fs::exists(options.out_dir / "dataset.json"));
  // An existing dataset is kept unless --overwrite.
  EXPECT_THAT(RuntimeErrorOf([&] { ImportDataset(options); }),
              HasSubstr("a dataset already exists there"));
  EXPECT_TRUE(fs::exists(options.out_dir / "dataset.json"));
  // A corrupt image in the middle: the import fails naming it, and the
  // old dataset.json is gone, so the half-rewritten folder is not a dataset.
  const fs::path bad = tmp.path() / "b" / "frame4.png";
  std::ofstream(bad, std::ios::trunc) << "garbage";
  options.overwrite = true;
  EXPECT_THAT(RuntimeErrorOf([&] { ImportDataset(options); }),
              HasSubstr(bad.string() + ": cannot read image"));
  EXPECT_FALSE(fs::exists(options.out_dir / "dataset.json"));
}

TEST(DatasetImport, BadInputsAreNamed) {
  TempDir tmp;
  DatasetImportOptions options;
  options.calibration_files = {WriteJsonCalibration(tmp.path(), 1)};
  options.out_dir = tmp.path() / "ds";
  fs::create_directories(tmp.path() / "empty");
  options.inputs = {tmp.path() / "empty"};
  EXPECT_THAT(RuntimeErrorOf([&] { ImportDataset(options); }), HasSubstr("empty: no images"));
  options.inputs = {tmp.path() / "nothing"};
  EXPECT_THAT(RuntimeErrorOf([&] { ImportDataset(options); }),
              HasSubstr("nothing: input not found"));
  std::ofstream(tmp.path() / "fake.avi") << "not a video";
  options.inputs = {tmp.path() / "fake.avi"};
  EXPECT_THAT(RuntimeErrorOf([&] { ImportDataset(options); }),
              HasSubstr("fake.avi: cannot open as a video"));
  options.inputs = {};
  EXPECT_THROW(ImportDataset(options), std::invalid_argument);
}

}  // namespace
}  // namespace mvpose
