// A dataset is a folder (docs/datasets.md):
//   dataset.json            format version, cameras, fps, frame count, image
//                           name pattern, units, subjects, generator settings
//   calibration.json        see calibration.h
//   cam<i>/<frame:06d>.png  images
//   groundtruth.jsonl       optional, see records.h
//   shapes/<subject>.json   optional subject body shapes (sq::BodyShape JSON)
//   masks/cam<i>/<frame:06d>.png  optional true foreground (diagnostics only)
//   background/cam<i>/<k:06d>.png optional background plates: k = 0 .. B-1
//                           images of the empty scene (no subject), B =
//                           dataset.json "background_frames" (default 0)
// Camera folders are named after the calibration's cameras ("cam0", ...).
#pragma once

#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "mvpose/calibration.h"
#include "mvpose/records.h"
#include "mvpose/sq/body.h"

namespace mvpose {

struct SubjectInfo {
  std::string id;                 // e.g. "subject0"
  double vertex_error_cm = 0;     // model vertex error (Q11) to the generic shape
  bool has_shape = false;         // shapes/<id>.json exists
};

struct DatasetInfo {
  int format_version = 1;
  std::vector<std::string> camera_names;  // in calibration order
  double fps = 20.0;
  int num_frames = 0;
  int first_frame = 0;
  // Relative image path; "{camera}" is the camera name, "{frame}" the
  // zero-padded frame number (6 digits).
  std::string image_pattern = "{camera}/{frame}.png";
  std::string mask_pattern = "masks/{camera}/{frame}.png";
  // Background plates: background_frames images per camera of the empty
  // scene (same cameras, no subject), numbered 0 .. background_frames - 1
  // ({frame} = the plate number), for the background model's bootstrap.
  int background_frames = 0;
  std::string background_pattern = "background/{camera}/{frame}.png";
  std::string units = "m";
  std::vector<SubjectInfo> subjects;
  std::string generator;  // free-form JSON text of the generator's settings ("" if recorded)

  // Checks every field: version 1, units "m", at least one camera, camera
  // names and subject ids usable as file names ([A-Za-z0-9_.-], unique),
  // fps > 0, num_frames >= 0, first_frame >= 0, patterns relative with
  // {frame} (and {camera} if there are several cameras) and an image
  // extension (.png, .jpg, .jpeg, .bmp, .tif, .tiff; masks lossless), the
  // three patterns distinct, background_frames in 0..999999, vertex errors
  // finite >= 0, generator empty or a JSON object.
  bool IsValid(std::string* why = nullptr) const;
  // Relative path of an image or mask from a pattern.
  static std::string ExpandPattern(const std::string& pattern, const std::string& camera,
                                   int frame);
};

// dataset.json text (pretty-printed) and its parser (errors name `source`
// and the field; the result passes IsValid()). has_shape is not stored:
// Dataset::Open() derives it from the files. "background_frames" and
// "background_pattern" are written only for a dataset with plates and are
// optional when read (0 plates, the default pattern), so older dataset.json
// files stay valid and plate-less datasets keep their dataset.json text.
std::string DatasetInfoToJson(const DatasetInfo& info);
DatasetInfo DatasetInfoFromJson(std::string_view json_text, std::string_view source = "<string>");

class Dataset {
 public:
  // Opens and validates dataset.json and calibration.json (camera names and
  // count must agree). Throws std::runtime_error naming file and field.
  static Dataset Open(const std::filesystem::path& dir);

  const std::filesystem::path& dir() const { return dir_; }
  const DatasetInfo& info() const { return info_; }
  const Calibration& calibration() const { return calibration_; }
  int NumCameras() const { return static_cast<int>(calibration_.cameras.size()); }

  // Frames are numbered first_frame .. first_frame + num_frames - 1.
  // Camera or frame out of range: std::invalid_argument.
  std::filesystem::path ImagePath(int camera, int frame) const;
  std::filesystem::path MaskPath(int camera, int frame) const;
  // Loads a BGR image; throws naming the file if it is missing, corrupt or
  // its size differs from the calibration.
  cv::Mat LoadImage(int camera, int frame) const;
  // Loads a true-foreground mask (8-bit, 255 = subject); throws if absent.
  cv::Mat LoadMask(int camera, int frame) const;
  bool HasMasks() const;
  // The images of all cameras of a frame (LoadImage), calibration order.
  std::vector<cv::Mat> LoadFrame(int frame) const;

  // Background plates (images of the empty scene), k = 0 ..
  // NumBackgroundFrames() - 1. Camera or plate out of range:
  // std::invalid_argument. LoadBackground loads a BGR image and throws
  // std::runtime_error naming the file if it is missing, corrupt or of a
  // size other than the calibrated one.
  int NumBackgroundFrames() const { return info_.background_frames; }
  std::filesystem::path BackgroundPath(int camera, int k) const;
  cv::Mat LoadBackground(int camera, int k) const;
  // Plate k of all cameras, calibration order (the loader of
  // Preprocessor::Bootstrap's plates).
  std::vector<cv::Mat> LoadBackgroundFrame(int k) const;

  bool HasGroundTruth() const;
  std::vector<FrameRecord> LoadGroundTruth() const;
  // shapes/<subject_id>.json, or nullopt if there is none.
  std::optional<sq::BodyShape> LoadSubjectShape(const std::string& subject_id) const;

  // A few lines for people: cameras, frames, fps, subjects, what is present.
  std::string Summary() const;

 private:
  std::filesystem::path dir_;
  DatasetInfo info_;
  Calibration calibration_;
};

// Checks a dataset's files: every image present, decodable and of the
// calibrated size; the same for masks if the dataset has any and for every
// background plate dataset.json declares; the ground
// truth and subject shapes readable. `progress(done, total)` is called
// from the calling thread; the work runs in parallel.
struct DatasetCheck {
  int images_checked = 0;
  int masks_checked = 0;
  int backgrounds_checked = 0;  // background plates (all cameras)
  int ground_truth_frames = 0;
  std::vector<std::string> problems;  // one message per bad file

  bool ok() const { return problems.empty(); }
};
DatasetCheck CheckDataset(const Dataset& dataset,
                          const std::function<void(int, int)>& progress = {});

// Writes a dataset folder. Files are written atomically; dataset.json is
// written last (by Finish), so a folder without it is an incomplete dataset.
// The constructor validates `info` and `calibration` (std::invalid_argument;
// empty info.camera_names are taken from the calibration, otherwise they
// must equal its camera names in order), creates the folders and removes
// an existing dataset.json, so that an interrupted rewrite of a dataset is
// never mistaken for a complete one.
class DatasetWriter {
 public:
  DatasetWriter(std::filesystem::path dir, DatasetInfo info, Calibration calibration);
  // 8-bit, 1 or 3 channels (BGR), of the calibrated size; encoded by the
  // pattern's extension. Thread-safe for different (camera, frame).
  void WriteImage(int camera, int frame, const cv::Mat& image) const;
  // 8-bit single channel, of the calibrated size. Thread-safe as above.
  void WriteMask(int camera, int frame, const cv::Mat& mask) const;
  // Background plate k (0 .. info().background_frames - 1) of a camera;
  // image requirements and thread safety as WriteImage.
  void WriteBackground(int camera, int k, const cv::Mat& image) const;
  void WriteSubjectShape(const std::string& subject_id, const sq::BodyShape& shape) const;
  // Frames must lie in the dataset's range.
  void WriteGroundTruth(const std::vector<FrameRecord>& records) const;
  // Writes calibration.json and dataset.json (with info(), possibly
  // updated). Throws std::runtime_error, writing no dataset.json, if an
  // image of the dataset's frames or a declared background plate is
  // missing.
  void Finish();
  // Not to be changed while images are being written.
  DatasetInfo& info() { return info_; }
  const std::filesystem::path& dir() const { return dir_; }

 private:
  std::filesystem::path dir_;
  DatasetInfo info_;
  Calibration calibration_;
};

}  // namespace mvpose
