// Dataset folders (layout in dataset.h, docs/datasets.md).
#include "mvpose/dataset.h"

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <set>
#include <sstream>
#include <stdexcept>

#include <tbb/parallel_for.h>
#include <opencv2/imgcodecs.hpp>

#include "io_json.h"
#include "mvpose/atomic_file.h"

namespace mvpose {
namespace {

using io::json;
namespace fs = std::filesystem;

constexpr const char* kFormat = "mvpose.dataset";
constexpr const char* kInfoFile = "dataset.json";
constexpr const char* kCalibrationFile = "calibration.json";
constexpr const char* kGroundTruthFile = "groundtruth.jsonl";
constexpr const char* kShapesDir = "shapes";

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

// Names that become file or folder names.
bool IsSafeName(const std::string& s) {
  if (s.empty() || s == "." || s == "..") return false;
  return std::all_of(s.begin(), s.end(), [](unsigned char c) {
    return std::isalnum(c) || c == '_' || c == '-' || c == '.';
  });
}

// Builds a new string (std::string::replace in a loop trips a GCC 12
// -Wrestrict false positive).
std::string ReplaceAll(const std::string& s, std::string_view from, std::string_view to) {
  std::string out;
  size_t pos = 0;
  for (size_t p; (p = s.find(from, pos)) != std::string::npos; pos = p + from.size()) {
    out.append(s, pos, p - pos);
    out.append(to);
  }
  out.append(s, pos, std::string::npos);
  return out;
}

std::string CheckPattern(const std::string& pattern, const char* what, bool need_camera,
                         bool lossless) {
  if (pattern.empty()) return std::string(what) + " is empty";
  if (pattern.find("{frame}") == std::string::npos)
    return std::string(what) + " \"" + pattern + "\" lacks {frame}";
  if (need_camera && pattern.find("{camera}") == std::string::npos) {
    return std::string(what) + " \"" + pattern + "\" lacks {camera} (needed with several cameras)";
  }
  const std::string rest = ReplaceAll(ReplaceAll(pattern, "{camera}", "x"), "{frame}", "x");
  if (rest.find_first_of("{}") != std::string::npos) {
    return std::string(what) + " \"" + pattern +
           "\": only {camera} and {frame} may appear in braces";
  }
  const fs::path p(rest);
  if (p.is_absolute() || rest.front() == '/')
    return std::string(what) + " \"" + pattern + "\" must be relative";
  for (const auto& part : p) {
    if (part == "..") return std::string(what) + " \"" + pattern + "\" must not contain \"..\"";
  }
  const std::string ext = Lower(p.extension().string());
  const bool lossless_ext = ext == ".png" || ext == ".bmp" || ext == ".tif" || ext == ".tiff";
  if (lossless && !lossless_ext) {
    return std::string(what) + " \"" + pattern +
           "\" needs a lossless image extension (.png, .bmp, .tif, .tiff)";
  }
  if (!lossless_ext && ext != ".jpg" && ext != ".jpeg") {
    return std::string(what) + " \"" + pattern +
           "\" needs an image extension (.png, .jpg, .jpeg, .bmp, .tif, .tiff)";
  }
  return {};
}

std::string SizeText(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

void CheckCameraPlate(const DatasetInfo& info, int num_cameras, int camera, int k,
                      const char* function) {
  if (camera < 0 || camera >= num_cameras) {
    throw std::invalid_argument(std::string(function) + ": camera index " + std::to_string(camera) +
                                " out of range [0, " + std::to_string(num_cameras) + ")");
  }
  if (k < 0 || k >= info.background_frames) {
    throw std::invalid_argument(std::string(function) + ": background plate " + std::to_string(k) +
                                " out of range [0, " + std::to_string(info.background_frames) +
                                ") (dataset.json background_frames = " +
                                std::to_string(info.background_frames) + ")");
  }
}

void CheckCameraFrame(const DatasetInfo& info, int num_cameras, int camera, int frame,
                      const char* function) {
  if (camera < 0 || camera >= num_cameras) {
    throw std::invalid_argument(std::string(function) + ": camera index " + std::to_string(camera) +
                                " out of range [0, " + std::to_string(num_cameras) + ")");
  }
  if (frame < info.first_frame || frame >= info.first_frame + info.num_frames) {
    throw std::invalid_argument(std::string(function) + ": frame " + std::to_string(frame) +
                                " out of range [" + std::to_string(info.first_frame) + ", " +
                                std::to_string(info.first_frame + info.num_frames) + ")");
  }
}

// Reads and decodes an image file; errors name the file.
cv::Mat ReadImageFile(const fs::path& path, int flags, const std::string& what) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw std::runtime_error(path.string() + ": " + what + " not found");
  const std::string bytes = io::ReadTextFile(path, what);
  if (bytes.empty()) throw std::runtime_error(path.string() + ": " + what + " is empty");
  cv::Mat image;
  try {
    const cv::Mat buffer(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data()));
    image = cv::imdecode(buffer, flags);
  } catch (const cv::Exception& e) {
    throw std::runtime_error(path.string() + ": cannot decode " + what + ": " + e.err);
  }
  if (image.empty())
    throw std::runtime_error(path.string() + ": cannot decode " + what +
                             " (corrupt or not an image)");
  return image;
}

void CheckSize(const cv::Mat& image, const sq::Camera& cam, const fs::path& path,
               const std::string& what) {
  if (image.cols != cam.width() || image.rows != cam.height()) {
    throw std::runtime_error(path.string() + ": " + what + " is " +
                             SizeText(image.cols, image.rows) + " but the calibration of camera " +
                             cam.name() + " says " + SizeText(cam.width(), cam.height()));
  }
}

void EncodeAndWrite(const fs::path& path, const cv::Mat& image) {
  std::vector<unsigned char> buffer;
  bool ok = false;
  try {
    ok = cv::imencode(path.extension().string(), image, buffer);
  } catch (const cv::Exception& e) {
    throw std::runtime_error(path.string() + ": cannot encode image: " + e.err);
  }
  if (!ok) throw std::runtime_error(path.string() + ": cannot encode image");
  WriteFileAtomically(
      path, std::string_view(reinterpret_cast<const char*>(buffer.data()), buffer.size()));
}

}  // namespace

// --- DatasetInfo ------------------------------------------------------------

bool DatasetInfo::IsValid(std::string* why) const {
  auto fail = [why](const std::string& m) {
    if (why != nullptr) *why = m;
    return false;
  };
  if (format_version != 1)
    return fail("format_version must be 1, got " + std::to_string(format_version));
  if (units != "m") return fail("units must be \"m\", got \"" + units + "\"");
  if (camera_names.empty()) return fail("no cameras");
  std::set<std::string> names;
  for (const std::string& n : camera_names) {
    if (!IsSafeName(n))
      return fail("camera name \"" + n + "\" is not usable as a folder name ([A-Za-z0-9_.-])");
    if (!names.insert(n).second) return fail("camera name \"" + n + "\" is used twice");
  }
  if (!(std::isfinite(fps) && fps > 0))
    return fail("fps must be a finite number > 0, got " + io::FormatNumber(fps));
  if (num_frames < 0) return fail("num_frames must be >= 0, got " + std::to_string(num_frames));
  if (first_frame < 0) return fail("first_frame must be >= 0, got " + std::to_string(first_frame));
  if (first_frame > 999999 - std::max(num_frames, 1) + 1)
    return fail("frame numbers must fit in 6 digits");
  const bool several = camera_names.size() > 1;
  std::string msg = CheckPattern(image_pattern, "image_pattern", several, false);
  if (!msg.empty()) return fail(msg);
  msg = CheckPattern(mask_pattern, "mask_pattern", several, true);
  if (!msg.empty()) return fail(msg);
  if (mask_pattern == image_pattern) return fail("mask_pattern equals image_pattern");
  if (background_frames < 0 || background_frames > 999999) {
    return fail("background_frames must be in 0..999999, got " +
                std::to_string(background_frames));
  }
  msg = CheckPattern(background_pattern, "background_pattern", several, false);
  if (!msg.empty()) return fail(msg);
  if (background_pattern == image_pattern || background_pattern == mask_pattern)
    return fail("background_pattern equals image_pattern or mask_pattern");
  std::set<std::string> ids;
  for (const SubjectInfo& s : subjects) {
    if (!IsSafeName(s.id))
      return fail("subject id \"" + s.id + "\" is not usable as a file name ([A-Za-z0-9_.-])");
    if (!ids.insert(s.id).second) return fail("subject id \"" + s.id + "\" is used twice");
    if (!(std::isfinite(s.vertex_error_cm) && s.vertex_error_cm >= 0)) {
      return fail("subject " + s.id + ": vertex_error_cm must be finite and >= 0, got " +
                  io::FormatNumber(s.vertex_error_cm));
    }
  }
  if (!generator.empty()) {
    json g;
    try {
      g = json::parse(generator);
    } catch (const json::exception& e) {
      return fail(std::string("generator is not valid JSON: ") + e.what());
    }
    if (!g.is_object()) return fail("generator must be a JSON object");
  }
  return true;
}

std::string DatasetInfo::ExpandPattern(const std::string& pattern, const std::string& camera,
                                       int frame) {
  char digits[16];
  std::snprintf(digits, sizeof(digits), "%06d", frame);
  return ReplaceAll(ReplaceAll(pattern, "{camera}", camera), "{frame}", digits);
}

std::string DatasetInfoToJson(const DatasetInfo& info) {
  std::string why;
  if (!info.IsValid(&why)) throw std::invalid_argument("DatasetInfoToJson: " + why);
  nlohmann::ordered_json root = nlohmann::ordered_json::object();
  root["format"] = kFormat;
  root["version"] = info.format_version;
  root["units"] = info.units;
  root["cameras"] = info.camera_names;
  root["fps"] = info.fps;
  root["num_frames"] = info.num_frames;
  root["first_frame"] = info.first_frame;
  root["image_pattern"] = info.image_pattern;
  root["mask_pattern"] = info.mask_pattern;
  if (info.background_frames > 0) {
    root["background_frames"] = info.background_frames;
    root["background_pattern"] = info.background_pattern;
  }
  nlohmann::ordered_json subjects = nlohmann::ordered_json::array();
  for (const SubjectInfo& s : info.subjects) {
    subjects.push_back({{"id", s.id}, {"vertex_error_cm", s.vertex_error_cm}});
  }
  root["subjects"] = subjects;
  if (!info.generator.empty()) root["generator"] = nlohmann::ordered_json::parse(info.generator);
  return root.dump(2) + "\n";
}

DatasetInfo DatasetInfoFromJson(std::string_view json_text, std::string_view source) {
  const json root = io::Parse(json_text, source);
  io::RequireObject(root, source, "");
  const json& format = io::Field(root, "format", source, "", std::string("\"") + kFormat + "\"");
  if (!format.is_string() || format.get<std::string>() != kFormat) {
    io::Fail(source, "format",
             std::string("expected \"") + kFormat + "\", got " + io::Describe(format));
  }
  DatasetInfo info;
  const json& version = io::Field(root, "version", source, "", "1");
  if (!version.is_number_integer() || version.get<long long>() != 1) {
    io::Fail(source, "version", "expected 1, got " + io::Describe(version));
  }
  info.units = io::String(io::Field(root, "units", source, "", "\"m\""), source, "units");
  if (info.units != "m") io::Fail(source, "units", "expected \"m\", got \"" + info.units + "\"");
  const json& cameras = io::Field(root, "cameras", source, "", "an array of camera names");
  if (!cameras.is_array() || cameras.empty()) {
    io::Fail(source, "cameras",
             "expected a non-empty array of camera names, got " + io::Describe(cameras));
  }
  for (size_t i = 0; i < cameras.size(); ++i) {
    info.camera_names.push_back(io::String(cameras[i], source, io::Index("cameras", i)));
  }
  const json& fps = io::Field(root, "fps", source, "", "a number > 0");
  info.fps = io::FiniteNumber(fps, source, "fps");
  if (!(info.fps > 0))
    io::Fail(source, "fps", "expected a number > 0, got " + io::FormatNumber(info.fps));
  info.num_frames =
      static_cast<int>(io::Integer(io::Field(root, "num_frames", source, "", "an integer >= 0"),
                                   source, "num_frames", 0, "an integer >= 0"));
  if (const json* f = io::OptionalField(root, "first_frame")) {
    info.first_frame =
        static_cast<int>(io::Integer(*f, source, "first_frame", 0, "an integer >= 0"));
  }
  if (const json* p = io::OptionalField(root, "image_pattern"))
    info.image_pattern = io::String(*p, source, "image_pattern");
  if (const json* p = io::OptionalField(root, "mask_pattern"))
    info.mask_pattern = io::String(*p, source, "mask_pattern");
  if (const json* b = io::OptionalField(root, "background_frames")) {
    info.background_frames = static_cast<int>(
        io::Integer(*b, source, "background_frames", 0, "an integer >= 0 (background plates per camera)"));
  }
  if (const json* p = io::OptionalField(root, "background_pattern"))
    info.background_pattern = io::String(*p, source, "background_pattern");
  if (const json* subjects = io::OptionalField(root, "subjects")) {
    if (!subjects->is_array())
      io::Fail(source, "subjects", "expected an array, got " + io::Describe(*subjects));
    for (size_t i = 0; i < subjects->size(); ++i) {
      const std::string p = io::Index("subjects", i);
      const json& s = (*subjects)[i];
      io::RequireObject(s, source, p);
      SubjectInfo subject;
      subject.id = io::String(io::Field(s, "id", source, p, "a string"), source, io::Join(p, "id"));
      if (const json* v = io::OptionalField(s, "vertex_error_cm")) {
        subject.vertex_error_cm = io::FiniteNumber(*v, source, io::Join(p, "vertex_error_cm"));
      }
      info.subjects.push_back(subject);
    }
  }
  if (const json* g = io::OptionalField(root, "generator")) {
    if (!g->is_null()) {
      io::RequireObject(*g, source, "generator");
      info.generator = g->dump();
    }
  }
  std::string why;
  if (!info.IsValid(&why)) io::Fail(source, "", why);
  return info;
}

// --- Dataset ----------------------------------------------------------------

Dataset Dataset::Open(const std::filesystem::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    throw std::runtime_error(dir.string() + ": dataset folder not found");
  Dataset d;
  d.dir_ = dir;
  const fs::path info_path = dir / kInfoFile;
  if (!fs::exists(info_path, ec)) {
    throw std::runtime_error(
        info_path.string() +
        ": not found (not a dataset folder, or an incomplete one: dataset.json is written "
        "last)");
  }
  d.info_ =
      DatasetInfoFromJson(io::ReadTextFile(info_path, "dataset description"), info_path.string());
  const fs::path calib_path = dir / kCalibrationFile;
  d.calibration_ = ReadCalibration(calib_path);
  std::vector<std::string> calib_names;
  for (const sq::Camera& c : d.calibration_.cameras) calib_names.push_back(c.name());
  if (calib_names != d.info_.camera_names) {
    auto list = [](const std::vector<std::string>& v) {
      std::string s;
      for (const auto& n : v) s += (s.empty() ? "" : ", ") + n;
      return "[" + s + "]";
    };
    throw std::runtime_error(info_path.string() + ": cameras " + list(d.info_.camera_names) +
                             " differ from " + calib_path.string() + " " + list(calib_names) +
                             " (names and order must agree)");
  }
  for (SubjectInfo& s : d.info_.subjects)
    s.has_shape = fs::exists(dir / kShapesDir / (s.id + ".json"), ec);
  return d;
}

std::filesystem::path Dataset::ImagePath(int camera, int frame) const {
  CheckCameraFrame(info_, NumCameras(), camera, frame, "Dataset::ImagePath");
  return dir_ / DatasetInfo::ExpandPattern(info_.image_pattern, info_.camera_names[camera], frame);
}

std::filesystem::path Dataset::MaskPath(int camera, int frame) const {
  CheckCameraFrame(info_, NumCameras(), camera, frame, "Dataset::MaskPath");
  return dir_ / DatasetInfo::ExpandPattern(info_.mask_pattern, info_.camera_names[camera], frame);
}

cv::Mat Dataset::LoadImage(int camera, int frame) const {
  const fs::path path = ImagePath(camera, frame);
  const std::string what =
      "image (camera " + info_.camera_names[camera] + ", frame " + std::to_string(frame) + ")";
  cv::Mat image = ReadImageFile(path, cv::IMREAD_COLOR, what);
  CheckSize(image, calibration_.cameras[camera], path, what);
  return image;
}

cv::Mat Dataset::LoadMask(int camera, int frame) const {
  const fs::path path = MaskPath(camera, frame);
  const std::string what =
      "mask (camera " + info_.camera_names[camera] + ", frame " + std::to_string(frame) + ")";
  cv::Mat mask = ReadImageFile(path, cv::IMREAD_GRAYSCALE, what);
  CheckSize(mask, calibration_.cameras[camera], path, what);
  return mask;
}

std::vector<cv::Mat> Dataset::LoadFrame(int frame) const {
  std::vector<cv::Mat> images;
  for (int c = 0; c < NumCameras(); ++c) images.push_back(LoadImage(c, frame));
  return images;
}

std::filesystem::path Dataset::BackgroundPath(int camera, int k) const {
  CheckCameraPlate(info_, NumCameras(), camera, k, "Dataset::BackgroundPath");
  return dir_ / DatasetInfo::ExpandPattern(info_.background_pattern, info_.camera_names[camera], k);
}

cv::Mat Dataset::LoadBackground(int camera, int k) const {
  const fs::path path = BackgroundPath(camera, k);
  const std::string what = "background plate (camera " + info_.camera_names[camera] + ", plate " +
                           std::to_string(k) + " of " + std::to_string(info_.background_frames) +
                           " declared in dataset.json)";
  cv::Mat image = ReadImageFile(path, cv::IMREAD_COLOR, what);
  CheckSize(image, calibration_.cameras[camera], path, what);
  return image;
}

std::vector<cv::Mat> Dataset::LoadBackgroundFrame(int k) const {
  std::vector<cv::Mat> images;
  for (int c = 0; c < NumCameras(); ++c) images.push_back(LoadBackground(c, k));
  return images;
}

bool Dataset::HasMasks() const {
  if (info_.num_frames == 0) return false;
  std::error_code ec;
  return fs::exists(MaskPath(0, info_.first_frame), ec);
}

bool Dataset::HasGroundTruth() const {
  std::error_code ec;
  return fs::exists(dir_ / kGroundTruthFile, ec);
}

std::vector<FrameRecord> Dataset::LoadGroundTruth() const {
  const fs::path path = dir_ / kGroundTruthFile;
  std::vector<FrameRecord> records = ReadFrameRecords(path);
  for (const FrameRecord& r : records) {
    if (r.frame < info_.first_frame || r.frame >= info_.first_frame + info_.num_frames) {
      throw std::runtime_error(path.string() + ": frame " + std::to_string(r.frame) +
                               " lies outside the dataset's frames [" +
                               std::to_string(info_.first_frame) + ", " +
                               std::to_string(info_.first_frame + info_.num_frames) + ")");
    }
  }
  return records;
}

std::optional<sq::BodyShape> Dataset::LoadSubjectShape(const std::string& subject_id) const {
  if (!IsSafeName(subject_id)) {
    throw std::invalid_argument("Dataset::LoadSubjectShape: \"" + subject_id +
                                "\" is not a subject id");
  }
  const fs::path path = dir_ / kShapesDir / (subject_id + ".json");
  std::error_code ec;
  if (!fs::exists(path, ec)) return std::nullopt;
  return sq::ReadBodyShape(path);
}

std::string Dataset::Summary() const {
  std::ostringstream s;
  s.setf(std::ios::fixed);
  s.precision(1);
  const int last = info_.first_frame + info_.num_frames - 1;
  s << "dataset " << dir_.string() << "\n";
  s << "  " << NumCameras() << " cameras, " << info_.num_frames << " frames";
  if (info_.num_frames > 0) s << " (" << info_.first_frame << ".." << last << ")";
  s << " at " << info_.fps << " fps (" << info_.num_frames / info_.fps << " s), images "
    << info_.image_pattern << "\n";
  for (const sq::Camera& c : calibration_.cameras) {
    s.precision(1);
    s << "  " << c.name() << ": " << c.width() << "x" << c.height() << " px, f = " << c.K()(0, 0)
      << "/" << c.K()(1, 1) << " px, centre (";
    s.precision(3);
    // + 0.0 turns -0 into 0 for printing.
    s << c.center().x() + 0.0 << ", " << c.center().y() + 0.0 << ", " << c.center().z() + 0.0
      << ") m" << (c.distortion().IsZero() ? "" : ", distorted") << "\n";
  }
  s.precision(1);
  if (info_.subjects.empty()) {
    s << "  subjects: none listed\n";
  } else {
    s << "  subjects:";
    for (const SubjectInfo& sub : info_.subjects) {
      s << " " << sub.id << " (vertex error to the generic model " << sub.vertex_error_cm << " cm"
        << (sub.has_shape ? ", shape" : "") << ")";
    }
    s << "\n";
  }
  s << "  ground truth: " << (HasGroundTruth() ? kGroundTruthFile : "none")
    << "; masks: " << (HasMasks() ? info_.mask_pattern : std::string("none"));
  if (info_.background_frames > 0)
    s << "; background plates: " << info_.background_frames << " per camera ("
      << info_.background_pattern << ")";
  s << "\n";
  if (!info_.generator.empty()) {
    std::string g = info_.generator;
    if (g.size() > 200) g = g.substr(0, 197) + "...";
    s << "  generator: " << g << "\n";
  } else {
    s << "  recorded (no generator settings)\n";
  }
  return s.str();
}

DatasetCheck CheckDataset(const Dataset& dataset, const std::function<void(int, int)>& progress) {
  DatasetCheck check;
  const DatasetInfo& info = dataset.info();
  const int num_cameras = dataset.NumCameras();
  const bool masks = dataset.HasMasks();
  const int per_frame = num_cameras * (masks ? 2 : 1);
  const int plates = info.background_frames * num_cameras;
  const int total = info.num_frames * per_frame + plates;
  std::mutex mutex;
  std::atomic<int> images{0}, mask_count{0}, plate_count{0};
  // Chunks of frames, so that progress is reported from this thread.
  constexpr int kChunk = 8;
  for (int f0 = 0; f0 < info.num_frames; f0 += kChunk) {
    const int f1 = std::min(info.num_frames, f0 + kChunk);
    tbb::parallel_for(0, (f1 - f0) * per_frame, [&](int k) {
      const int frame = info.first_frame + f0 + k / per_frame;
      const int j = k % per_frame;
      try {
        if (j < num_cameras) {
          dataset.LoadImage(j, frame);
          ++images;
        } else {
          dataset.LoadMask(j - num_cameras, frame);
          ++mask_count;
        }
      } catch (const std::exception& e) {
        std::lock_guard<std::mutex> lock(mutex);
        check.problems.push_back(e.what());
      }
    });
    if (progress) progress(f1 * per_frame, total);
  }
  for (int k0 = 0; k0 < plates; k0 += kChunk * num_cameras) {
    const int k1 = std::min(plates, k0 + kChunk * num_cameras);
    tbb::parallel_for(k0, k1, [&](int k) {
      try {
        dataset.LoadBackground(k % num_cameras, k / num_cameras);
        ++plate_count;
      } catch (const std::exception& e) {
        std::lock_guard<std::mutex> lock(mutex);
        check.problems.push_back(e.what());
      }
    });
    if (progress) progress(info.num_frames * per_frame + k1, total);
  }
  // Parallel order is arbitrary; sorted messages list files in order.
  std::sort(check.problems.begin(), check.problems.end());
  check.images_checked = images;
  check.masks_checked = mask_count;
  check.backgrounds_checked = plate_count;
  if (dataset.HasGroundTruth()) {
    try {
      check.ground_truth_frames = static_cast<int>(dataset.LoadGroundTruth().size());
    } catch (const std::exception& e) {
      check.problems.push_back(e.what());
    }
  }
  for (const SubjectInfo& s : info.subjects) {
    if (!s.has_shape) continue;
    try {
      dataset.LoadSubjectShape(s.id);
    } catch (const std::exception& e) {
      check.problems.push_back(e.what());
    }
  }
  return check;
}

// --- DatasetWriter ------------------------------------------------------------

DatasetWriter::DatasetWriter(std::filesystem::path dir, DatasetInfo info, Calibration calibration)
    : dir_(std::move(dir)), info_(std::move(info)), calibration_(std::move(calibration)) {
  if (calibration_.cameras.empty())
    throw std::invalid_argument("DatasetWriter: the calibration has no cameras");
  std::vector<std::string> names;
  for (const sq::Camera& c : calibration_.cameras) {
    std::string why;
    if (!c.IsValid(&why)) throw std::invalid_argument("DatasetWriter: " + why);
    names.push_back(c.name());
  }
  if (info_.camera_names.empty()) info_.camera_names = names;
  if (info_.camera_names != names) {
    throw std::invalid_argument(
        "DatasetWriter: info.camera_names differ from the calibration's camera names");
  }
  std::string why;
  if (!info_.IsValid(&why))
    throw std::invalid_argument("DatasetWriter: " + dir_.string() + ": " + why);
  std::error_code ec;
  fs::create_directories(dir_, ec);
  if (ec)
    throw std::runtime_error(dir_.string() + ": cannot create dataset folder: " + ec.message());
  fs::remove(dir_ / kInfoFile, ec);
  if (ec)
    throw std::runtime_error((dir_ / kInfoFile).string() + ": cannot remove: " + ec.message());
  // Created here rather than by concurrent writers.
  for (const std::string& n : info_.camera_names) {
    const fs::path first =
        dir_ / DatasetInfo::ExpandPattern(info_.image_pattern, n, info_.first_frame);
    fs::create_directories(first.parent_path(), ec);
    if (ec)
      throw std::runtime_error(first.parent_path().string() +
                               ": cannot create folder: " + ec.message());
    if (info_.background_frames > 0) {
      const fs::path plate = dir_ / DatasetInfo::ExpandPattern(info_.background_pattern, n, 0);
      fs::create_directories(plate.parent_path(), ec);
      if (ec)
        throw std::runtime_error(plate.parent_path().string() +
                                 ": cannot create folder: " + ec.message());
    }
  }
}

void DatasetWriter::WriteImage(int camera, int frame, const cv::Mat& image) const {
  CheckCameraFrame(info_, static_cast<int>(calibration_.cameras.size()), camera, frame,
                   "DatasetWriter::WriteImage");
  const fs::path path =
      dir_ / DatasetInfo::ExpandPattern(info_.image_pattern, info_.camera_names[camera], frame);
  if (image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3)) {
    throw std::invalid_argument("DatasetWriter::WriteImage: " + path.string() +
                                ": expected an 8-bit image with 1 or 3 channels");
  }
  const sq::Camera& cam = calibration_.cameras[camera];
  if (image.cols != cam.width() || image.rows != cam.height()) {
    throw std::invalid_argument("DatasetWriter::WriteImage: " + path.string() + ": image is " +
                                SizeText(image.cols, image.rows) + " but camera " + cam.name() +
                                " is " + SizeText(cam.width(), cam.height()));
  }
  EncodeAndWrite(path, image);
}

void DatasetWriter::WriteBackground(int camera, int k, const cv::Mat& image) const {
  CheckCameraPlate(info_, static_cast<int>(calibration_.cameras.size()), camera, k,
                   "DatasetWriter::WriteBackground");
  const fs::path path =
      dir_ / DatasetInfo::ExpandPattern(info_.background_pattern, info_.camera_names[camera], k);
  if (image.depth() != CV_8U || (image.channels() != 1 && image.channels() != 3)) {
    throw std::invalid_argument("DatasetWriter::WriteBackground: " + path.string() +
                                ": expected an 8-bit image with 1 or 3 channels");
  }
  const sq::Camera& cam = calibration_.cameras[camera];
  if (image.cols != cam.width() || image.rows != cam.height()) {
    throw std::invalid_argument("DatasetWriter::WriteBackground: " + path.string() +
                                ": image is " + SizeText(image.cols, image.rows) + " but camera " +
                                cam.name() + " is " + SizeText(cam.width(), cam.height()));
  }
  EncodeAndWrite(path, image);
}

void DatasetWriter::WriteMask(int camera, int frame, const cv::Mat& mask) const {
  CheckCameraFrame(info_, static_cast<int>(calibration_.cameras.size()), camera, frame,
                   "DatasetWriter::WriteMask");
  const fs::path path =
      dir_ / DatasetInfo::ExpandPattern(info_.mask_pattern, info_.camera_names[camera], frame);
  if (mask.type() != CV_8UC1) {
    throw std::invalid_argument("DatasetWriter::WriteMask: " + path.string() +
                                ": expected an 8-bit single-channel mask");
  }
  const sq::Camera& cam = calibration_.cameras[camera];
  if (mask.cols != cam.width() || mask.rows != cam.height()) {
    throw std::invalid_argument("DatasetWriter::WriteMask: " + path.string() + ": mask is " +
                                SizeText(mask.cols, mask.rows) + " but camera " + cam.name() +
                                " is " + SizeText(cam.width(), cam.height()));
  }
  EncodeAndWrite(path, mask);
}

void DatasetWriter::WriteSubjectShape(const std::string& subject_id,
                                      const sq::BodyShape& shape) const {
  if (!IsSafeName(subject_id)) {
    throw std::invalid_argument("DatasetWriter::WriteSubjectShape: subject id \"" + subject_id +
                                "\" is not usable as a file name ([A-Za-z0-9_.-])");
  }
  const fs::path path = dir_ / kShapesDir / (subject_id + ".json");
  // BodyShapeToJson validates the shape (std::invalid_argument).
  WriteFileAtomically(path, sq::BodyShapeToJson(shape));
}

void DatasetWriter::WriteGroundTruth(const std::vector<FrameRecord>& records) const {
  for (const FrameRecord& r : records) {
    if (r.frame < info_.first_frame || r.frame >= info_.first_frame + info_.num_frames) {
      throw std::invalid_argument("DatasetWriter::WriteGroundTruth: frame " +
                                  std::to_string(r.frame) + " outside the dataset's frames [" +
                                  std::to_string(info_.first_frame) + ", " +
                                  std::to_string(info_.first_frame + info_.num_frames) + ")");
    }
  }
  WriteFrameRecords(dir_ / kGroundTruthFile, records);
}

void DatasetWriter::Finish() {
  std::string why;
  if (!info_.IsValid(&why)) throw std::invalid_argument("DatasetWriter::Finish: " + why);
  std::vector<std::string> names;
  for (const sq::Camera& c : calibration_.cameras) names.push_back(c.name());
  if (info_.camera_names != names) {
    throw std::invalid_argument(
        "DatasetWriter::Finish: info.camera_names differ from the calibration's camera names");
  }
  std::error_code ec;
  int missing = 0;
  std::string first_missing;
  for (int f = info_.first_frame; f < info_.first_frame + info_.num_frames; ++f) {
    for (const std::string& n : info_.camera_names) {
      const fs::path p = dir_ / DatasetInfo::ExpandPattern(info_.image_pattern, n, f);
      if (!fs::exists(p, ec)) {
        if (missing++ == 0) first_missing = p.string();
      }
    }
  }
  if (missing > 0) {
    throw std::runtime_error(dir_.string() + ": " + std::to_string(missing) +
                             " image(s) missing, first " + first_missing +
                             "; dataset.json not written");
  }
  for (int k = 0; k < info_.background_frames; ++k) {
    for (const std::string& n : info_.camera_names) {
      const fs::path p = dir_ / DatasetInfo::ExpandPattern(info_.background_pattern, n, k);
      if (!fs::exists(p, ec)) {
        if (missing++ == 0) first_missing = p.string();
      }
    }
  }
  if (missing > 0) {
    throw std::runtime_error(dir_.string() + ": " + std::to_string(missing) +
                             " background plate(s) missing (background_frames = " +
                             std::to_string(info_.background_frames) + "), first " +
                             first_missing + "; dataset.json not written");
  }
  for (SubjectInfo& s : info_.subjects)
    s.has_shape = fs::exists(dir_ / kShapesDir / (s.id + ".json"), ec);
  WriteCalibration(dir_ / kCalibrationFile, calibration_);
  WriteFileAtomically(dir_ / kInfoFile, DatasetInfoToJson(info_));
}

}  // namespace mvpose
