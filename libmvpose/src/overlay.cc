#include "mvpose/overlay.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "mvpose/atomic_file.h"
#include "mvpose/evaluation.h"
#include "mvpose/plot.h"
#include "mvpose/sq/kinematics.h"

namespace mvpose {
namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr int kTitleBar = 30;  // pixels above the views

// Lines between the 8 locations, for records without a pose.
const std::vector<std::pair<sq::Location, sq::Location>>& LocationEdges() {
  using L = sq::Location;
  static const std::vector<std::pair<L, L>> kEdges = {
      {L::kTorsoCentre, L::kHeadCentre},      {L::kTorsoCentre, L::kLeftShoulder},
      {L::kLeftShoulder, L::kLeftElbow},      {L::kLeftElbow, L::kLeftWrist},
      {L::kTorsoCentre, L::kRightShoulder},   {L::kRightShoulder, L::kRightElbow},
      {L::kRightElbow, L::kRightWrist}};
  return kEdges;
}

// Line widths grow with the image so that they stay visible.
int Thickness(const cv::Mat& image) { return image.cols >= 500 ? 2 : 1; }

void DrawPerson(cv::Mat* image, const sq::Camera& camera, const sq::View& view,
                const sq::Raycaster& raycaster, const PersonRecord& person, OverlaySource source,
                bool marks = true) {
  cv::Mat& img = *image;
  const cv::Scalar colour = OverlayColour(source);
  const int thick = Thickness(img);
  auto project = [&](const Eigen::Vector3d& X, cv::Point2d* p) {
    Eigen::Vector2d px;
    if (!camera.Project(X, &px) || !px.allFinite()) return false;
    // Far outside the image: skip rather than draw a huge line.
    if (std::abs(px.x()) > 4.0 * img.cols || std::abs(px.y()) > 4.0 * img.rows) return false;
    *p = cv::Point2d(px.x(), px.y());
    return true;
  };
  constexpr int kShift = 3;
  auto fix = [](cv::Point2d p) {
    return cv::Point(static_cast<int>(std::lround(p.x * (1 << kShift))),
                     static_cast<int>(std::lround(p.y * (1 << kShift))));
  };

  if (person.pose_dim > 0) {
    const sq::PosedBody body = sq::PoseBody(raycaster.shape(), person.full_pose);
    auto scene = raycaster.NewScene(body);
    const sq::PixelRect roi = scene->BoundingRect(view);
    if (!roi.IsEmpty()) {
      for (const Eigen::Vector2i& p : scene->Outline(view, roi)) {
        for (int dy = 0; dy < thick; ++dy) {
          for (int dx = 0; dx < thick; ++dx) {
            const int x = p.x() + dx, y = p.y() + dy;
            if (x >= 0 && y >= 0 && x < img.cols && y < img.rows) {
              img.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uchar>(colour[0]), static_cast<uchar>(colour[1]),
                                                  static_cast<uchar>(colour[2]));
            }
          }
        }
      }
    }
    const cv::Scalar bone = colour * 0.6 + cv::Scalar(255, 255, 255) * 0.4;
    for (const auto& [a, b] : SkeletonEdges()) {
      cv::Point2d pa, pb;
      if (project(body.JointOf(a), &pa) && project(body.JointOf(b), &pb)) {
        cv::line(img, fix(pa), fix(pb), bone, thick, cv::LINE_AA, kShift);
      }
    }
  } else {
    for (const auto& [a, b] : LocationEdges()) {
      cv::Point2d pa, pb;
      if (project(person.LocationOf(a), &pa) && project(person.LocationOf(b), &pb)) {
        cv::line(img, fix(pa), fix(pb), colour, thick, cv::LINE_AA, kShift);
      }
    }
  }
  if (!marks) return;
  const int radius = thick + 2;
  for (int l = 0; l < sq::kNumLocations; ++l) {
    cv::Point2d p;
    if (!project(person.locations[l], &p)) continue;
    cv::circle(img, fix(p), (radius + 1) << kShift, cv::Scalar(0, 0, 0), -1, cv::LINE_AA, kShift);
    cv::circle(img, fix(p), radius << kShift, colour, -1, cv::LINE_AA, kShift);
  }
  cv::Point2d head;
  if (project(person.LocationOf(sq::Location::kHeadCentre), &head)) {
    const std::string id = (source == OverlaySource::kGroundTruth ? "gt " : "est ") + std::to_string(person.id);
    // Ground truth labelled right of the head, estimates left of it, so
    // that the two labels of a well-recovered person do not overlap.
    int base = 0;
    const cv::Size ts = cv::getTextSize(id, kFont, 0.4 * thick, thick, &base);
    const int dx = source == OverlaySource::kGroundTruth ? 8 : -8 - ts.width;
    const cv::Point at(static_cast<int>(head.x) + dx, static_cast<int>(head.y) - 8);
    cv::putText(img, id, at, kFont, 0.4 * thick, cv::Scalar(0, 0, 0), thick + 2, cv::LINE_AA);
    cv::putText(img, id, at, kFont, 0.4 * thick, colour, thick, cv::LINE_AA);
  }
}

void CheckImage(const cv::Mat* image, const sq::Camera& camera) {
  if (image == nullptr || image->type() != CV_8UC3 || image->cols != camera.width() ||
      image->rows != camera.height()) {
    throw std::invalid_argument("overlay image: expected 8-bit BGR " + std::to_string(camera.width()) + "x" +
                                std::to_string(camera.height()) + " for camera " + camera.name());
  }
}

// The part of `img` around the people of `layers` (their joints and
// locations projected, 40 % margin, at least 3:4 wide), scaled to `height`
// rows; the whole image when no person projects into it.
cv::Mat CropToPeople(const cv::Mat& img, const sq::Camera& camera, const std::vector<OverlayLayer>& layers,
                     int height) {
  double x0 = 1e18, y0 = 1e18, x1 = -1e18, y1 = -1e18;
  auto add = [&](const Eigen::Vector3d& X) {
    Eigen::Vector2d p;
    if (!camera.Project(X, &p) || !p.allFinite()) return;
    if (p.x() < 0 || p.y() < 0 || p.x() >= img.cols || p.y() >= img.rows) return;
    x0 = std::min(x0, p.x());
    y0 = std::min(y0, p.y());
    x1 = std::max(x1, p.x());
    y1 = std::max(y1, p.y());
  };
  for (const OverlayLayer& layer : layers)
    for (std::size_t i = 0; i < layer.people.size(); ++i) {
      const PersonRecord& person = layer.people[i];
      for (const Eigen::Vector3d& l : person.locations) add(l);
      if (person.pose_dim > 0) {
        const sq::PosedBody body = sq::PoseBody(layer.models[i]->shape(), person.full_pose);
        for (int j = 0; j < sq::kNumJoints; ++j) add(body.JointOf(static_cast<sq::Joint>(j)));
      }
    }
  cv::Mat out = img;
  if (x1 >= x0 && y1 >= y0) {
    const double cx = 0.5 * (x0 + x1), cy = 0.5 * (y0 + y1);
    const double h = std::max(32.0, 1.4 * (y1 - y0));
    const double w = std::max(0.75 * h, 1.3 * (x1 - x0));
    cv::Rect box(static_cast<int>(std::floor(cx - 0.5 * w)), static_cast<int>(std::floor(cy - 0.5 * h)),
                 static_cast<int>(std::ceil(w)), static_cast<int>(std::ceil(h)));
    box &= cv::Rect(0, 0, img.cols, img.rows);
    if (box.width > 0 && box.height > 0) out = img(box);
  }
  cv::Mat scaled;
  const double f = static_cast<double>(height) / out.rows;
  cv::resize(out, scaled, cv::Size(std::max(1, static_cast<int>(std::lround(out.cols * f))), height), 0, 0,
             f < 1 ? cv::INTER_AREA : cv::INTER_LINEAR);
  return scaled;
}

const FrameRecord* FindFrame(const std::map<int, const FrameRecord*>& by_frame, int frame) {
  const auto it = by_frame.find(frame);
  return it == by_frame.end() ? nullptr : it->second;
}

}  // namespace

std::string FrameFileName(int frame) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "frame_%06d.png", frame);
  return buf;
}

cv::Scalar OverlayColour(OverlaySource source) {
  // BGR: ground truth green, estimate orange (distinguishable for the
  // common colour-vision deficiencies by brightness as well as hue); the
  // model before adaptation light grey, the adapted one magenta.
  switch (source) {
    case OverlaySource::kGroundTruth: return cv::Scalar(90, 220, 40);
    case OverlaySource::kEstimate: return cv::Scalar(20, 120, 255);
    case OverlaySource::kBeforeAdaptation: return cv::Scalar(200, 200, 200);
    case OverlaySource::kAdapted: return cv::Scalar(230, 60, 230);
  }
  return cv::Scalar(255, 255, 255);
}

std::string OverlayLabel(OverlaySource source) {
  switch (source) {
    case OverlaySource::kGroundTruth: return "ground truth";
    case OverlaySource::kEstimate: return "estimate";
    case OverlaySource::kBeforeAdaptation: return "before adaptation";
    case OverlaySource::kAdapted: return "adapted";
  }
  return "?";
}

void DrawPersonOverlay(cv::Mat* image, const sq::Camera& camera, const sq::Raycaster& raycaster,
                       const PersonRecord& person, OverlaySource source) {
  CheckImage(image, camera);
  DrawPerson(image, camera, sq::View::Perspective(camera), raycaster, person, source);
}

void DrawOverlayLegend(cv::Mat* image, const std::string& title, const std::vector<OverlaySource>& sources) {
  if (image == nullptr || image->empty()) throw std::invalid_argument("overlay legend: empty image");
  cv::Mat& img = *image;
  const int bar = std::min(kTitleBar, img.rows);
  img(cv::Rect(0, 0, img.cols, bar)).setTo(cv::Scalar(25, 25, 25));
  cv::putText(img, title, {8, 20}, kFont, 0.55, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  int x = img.cols - 8;
  for (auto it = sources.rbegin(); it != sources.rend(); ++it) {
    const std::string label = OverlayLabel(*it);
    int base = 0;
    const cv::Size ts = cv::getTextSize(label, kFont, 0.5, 1, &base);
    x -= ts.width;
    cv::putText(img, label, {x, 20}, kFont, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    x -= 26;
    cv::rectangle(img, cv::Rect(x, 8, 18, 14), OverlayColour(*it), -1);
    x -= 16;
  }
}

const sq::Raycaster& OverlayModels::ForGroundTruth(int person_id) const {
  if (person_id >= 0 && person_id < static_cast<int>(ground_truth.size()) && ground_truth[person_id]) {
    return *ground_truth[person_id];
  }
  return *fallback;
}

OverlayModels OverlayModels::ForDataset(const Dataset& dataset, const std::optional<sq::BodyShape>& estimate_shape,
                                        double mesh_spacing) {
  sq::RaycasterOptions rc;
  rc.mesh_spacing = mesh_spacing;
  OverlayModels m;
  m.fallback = std::make_shared<const sq::Raycaster>(sq::BodyShape::Generic(), rc);
  m.estimate = estimate_shape ? std::make_shared<const sq::Raycaster>(*estimate_shape, rc) : m.fallback;
  for (const SubjectInfo& s : dataset.info().subjects) {
    const std::optional<sq::BodyShape> shape = dataset.LoadSubjectShape(s.id);
    m.ground_truth.push_back(shape ? std::make_shared<const sq::Raycaster>(*shape, rc) : m.fallback);
  }
  return m;
}

namespace {

// Views side by side, shorter ones padded at the bottom with `pad`, each
// followed by a `separator`-pixel column of that colour (0 = none).
cv::Mat JoinViews(std::vector<cv::Mat> views, const cv::Scalar& pad, int separator = 0,
                  const cv::Scalar& separator_colour = cv::Scalar()) {
  int rows = 0;
  for (const cv::Mat& v : views) rows = std::max(rows, v.rows);
  for (cv::Mat& v : views) {
    if (v.rows < rows) cv::copyMakeBorder(v, v, 0, rows - v.rows, 0, 0, cv::BORDER_CONSTANT, pad);
    if (separator > 0) cv::copyMakeBorder(v, v, 0, 0, 0, separator, cv::BORDER_CONSTANT, separator_colour);
  }
  cv::Mat joined;
  cv::hconcat(views, joined);
  return joined;
}

}  // namespace

cv::Mat DrawPreprocessingOverlay(const std::vector<cv::Mat>& images, const FramePreprocessing& pre, double scale) {
  if (!(scale > 0 && scale <= 4)) throw std::invalid_argument("DrawPreprocessingOverlay: scale must be in (0, 4]");
  std::vector<cv::Mat> tiles;
  for (std::size_t v = 0; v < images.size(); ++v) {
    cv::Mat bgr;
    if (images[v].channels() == 1) {
      cv::cvtColor(images[v], bgr, cv::COLOR_GRAY2BGR);
    } else {
      bgr = images[v].clone();
    }
    cv::Mat dimmed = 0.6 * bgr;
    if (v < pre.foreground.size() && !pre.foreground[v].empty() && pre.foreground[v].size() == bgr.size()) {
      cv::Mat red(bgr.size(), CV_8UC3, cv::Scalar(40, 40, 230));
      cv::Mat tinted;
      cv::addWeighted(bgr, 0.45, red, 0.55, 0, tinted);
      tinted.copyTo(dimmed, pre.foreground[v] > 0);
    }
    for (const PersonBlob& b : pre.blobs) {
      if (v < b.masks.size() && !b.masks[v].empty()) {
        std::vector<std::vector<cv::Point>> contours;
        cv::findContours(b.masks[v].clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
        cv::drawContours(dimmed, contours, -1, cv::Scalar(60, 220, 60), 2, cv::LINE_AA);
      }
      if (v < b.rois.size() && !b.rois[v].empty()) cv::rectangle(dimmed, b.rois[v], cv::Scalar(60, 220, 60), 1);
    }
    cv::Mat small;
    cv::resize(dimmed, small, cv::Size(), scale, scale, cv::INTER_AREA);
    tiles.push_back(small);
  }
  if (tiles.empty()) throw std::invalid_argument("DrawPreprocessingOverlay: no images");
  const cv::Mat row = JoinViews(std::move(tiles), cv::Scalar(255, 255, 255));
  cv::Mat out(row.rows + 44, row.cols, CV_8UC3, cv::Scalar(255, 255, 255));
  row.copyTo(out(cv::Rect(0, 44, row.cols, row.rows)));
  const std::string line1 = "frame " + std::to_string(pre.frame) + ": " + std::to_string(pre.blobs.size()) +
                            " person blob(s), " + std::to_string(pre.occupied_voxels) + " occupied voxels";
  cv::putText(out, line1, {8, 18}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(30, 30, 30), 1, cv::LINE_AA);
  cv::putText(out, pre.blob_stats.ToString() + "  (red: foreground, green: blob masks and ROIs)", {8, 37},
              cv::FONT_HERSHEY_SIMPLEX, 0.42, cv::Scalar(30, 30, 30), 1, cv::LINE_AA);
  return out;
}

cv::Mat RenderOverlayLayers(const Dataset& dataset, int frame, const std::vector<OverlayLayer>& layers,
                            double scale, const std::string& note, int crop_height) {
  if (!(scale >= 0.1 && scale <= 4)) throw std::invalid_argument("overlay scale: expected 0.1 .. 4");
  if (crop_height < 0 || crop_height > 4000) throw std::invalid_argument("overlay crop height: expected 0 .. 4000");
  for (const OverlayLayer& layer : layers) {
    if (layer.models.size() != layer.people.size())
      throw std::invalid_argument("overlay layer: " + std::to_string(layer.people.size()) + " people but " +
                                  std::to_string(layer.models.size()) + " models");
    for (const sq::Raycaster* m : layer.models)
      if (m == nullptr) throw std::invalid_argument("overlay layer: a person without a model");
  }
  std::vector<cv::Mat> views;
  for (int c = 0; c < dataset.NumCameras(); ++c) {
    const sq::Camera& full = dataset.calibration().cameras[c];
    const sq::Camera camera = scale == 1.0 ? full : full.Scaled(scale);
    cv::Mat img = dataset.LoadImage(c, frame);
    if (img.channels() == 1) cv::cvtColor(img, img, cv::COLOR_GRAY2BGR);
    if (img.cols != camera.width() || img.rows != camera.height()) {
      cv::resize(img, img, cv::Size(camera.width(), camera.height()), 0, 0, cv::INTER_AREA);
    }
    // Dim the photo a little so that the drawing stands out.
    img.convertTo(img, -1, 0.75, 0);
    const sq::View view = sq::View::Perspective(camera);
    for (const OverlayLayer& layer : layers)
      for (std::size_t i = 0; i < layer.people.size(); ++i)
        DrawPerson(&img, camera, view, *layer.models[i], layer.people[i], layer.source, layer.marks);
    if (crop_height > 0) img = CropToPeople(img, camera, layers, crop_height);
    cv::putText(img, camera.name(), {6, img.rows - 8}, kFont, 0.5, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
    cv::putText(img, camera.name(), {6, img.rows - 8}, kFont, 0.5, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    views.push_back(img);
  }
  // Views of different sizes: padded to the tallest, with a separator.
  cv::Mat joined = JoinViews(std::move(views), cv::Scalar(0, 0, 0), 2, cv::Scalar(25, 25, 25));
  cv::copyMakeBorder(joined, joined, kTitleBar, 0, 0, 0, cv::BORDER_CONSTANT, cv::Scalar(25, 25, 25));
  std::vector<OverlaySource> sources;
  for (const OverlayLayer& layer : layers)
    if (std::find(sources.begin(), sources.end(), layer.source) == sources.end()) sources.push_back(layer.source);
  std::string title = "frame " + std::to_string(frame);
  if (!note.empty()) title += "   " + note;
  DrawOverlayLegend(&joined, title, sources);
  return joined;
}

cv::Mat RenderFrameOverlay(const Dataset& dataset, int frame, const FrameRecord* ground_truth,
                           const FrameRecord* estimate, const OverlayModels& models, double scale,
                           const std::string& note) {
  std::vector<OverlayLayer> layers;
  if (ground_truth) {
    OverlayLayer& l = layers.emplace_back();
    l.source = OverlaySource::kGroundTruth;
    for (const PersonRecord& p : ground_truth->people) {
      l.people.push_back(p);
      l.models.push_back(&models.ForGroundTruth(p.id));
    }
  }
  if (estimate) {
    OverlayLayer& l = layers.emplace_back();
    l.source = OverlaySource::kEstimate;
    for (const PersonRecord& p : estimate->people) {
      l.people.push_back(p);
      l.models.push_back(models.estimate.get());
    }
  }
  return RenderOverlayLayers(dataset, frame, layers, scale, note);
}

bool RenderOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (out_dir.empty()) return fail("render out_dir: must not be empty");
  if (first_frame && last_frame && *first_frame > *last_frame) {
    return fail("render frames " + std::to_string(*first_frame) + ":" + std::to_string(*last_frame) +
                ": expected first <= last");
  }
  if (frame_step < 1) return fail("render frame_step: expected >= 1");
  if (png_step < 1) return fail("render png_step: expected >= 1");
  if (!(scale >= 0.1 && scale <= 4)) return fail("render scale: expected 0.1 .. 4");
  if (!(mesh_spacing > 1e-3 && mesh_spacing < 0.2)) return fail("render mesh_spacing: expected (0.001, 0.2) m");
  if (!(correct_threshold_m > 0 && std::isfinite(correct_threshold_m))) {
    return fail("render correct_threshold_m: expected a positive number");
  }
  if (estimate_shape) {
    std::string w;
    if (!estimate_shape->IsValid(&w)) return fail("render estimate_shape: " + w);
  }
  return true;
}

std::string RenderSummary::ToString() const {
  std::ostringstream s;
  s << "rendered " << frames_rendered << " frames";
  if (error_plot_written) {
    char buf[64];
    std::snprintf(buf, sizeof(buf), "; mean pose error %.1f cm", mean_error_cm);
    s << buf;
  }
  s << "\n";
  for (const auto& f : written_files) {
    if (f.extension() != ".png" || f.filename() == "error.png") s << "  wrote " << f.string() << "\n";
  }
  if (pngs_written > 0) s << "  wrote " << pngs_written << " overlay PNGs (frame_<F>.png)\n";
  for (const std::string& n : notes) s << "  note: " << n << "\n";
  return s.str();
}

RenderSummary RenderOverlays(const Dataset& dataset, const std::vector<FrameRecord>& estimates,
                             const RenderOptions& options, const std::function<void(int, int)>& progress) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument(why);
  const DatasetInfo& info = dataset.info();
  const int ds_first = info.first_frame;
  const int ds_last = info.first_frame + info.num_frames - 1;
  if (info.num_frames <= 0) throw std::invalid_argument(dataset.dir().string() + ": the dataset has no frames");
  const int first = options.first_frame.value_or(ds_first);
  const int last = options.last_frame.value_or(ds_last);
  if (first < ds_first || last > ds_last) {
    throw std::invalid_argument("render frames " + std::to_string(first) + ":" + std::to_string(last) +
                                ": outside the dataset's frames " + std::to_string(ds_first) + ":" +
                                std::to_string(ds_last));
  }

  RenderSummary summary;
  summary.mean_error_cm = std::numeric_limits<double>::quiet_NaN();

  std::vector<FrameRecord> ground_truth;
  if (options.ground_truth && dataset.HasGroundTruth()) ground_truth = dataset.LoadGroundTruth();
  std::map<int, const FrameRecord*> gt_by_frame, est_by_frame;
  for (const FrameRecord& r : ground_truth) gt_by_frame[r.frame] = &r;
  std::vector<int> outside;
  for (const FrameRecord& r : estimates) {
    if (r.frame < ds_first || r.frame > ds_last) {
      outside.push_back(r.frame);
      continue;
    }
    if (!est_by_frame.emplace(r.frame, &r).second) {
      throw std::invalid_argument("estimates: frame " + std::to_string(r.frame) + " occurs twice");
    }
  }
  if (!outside.empty()) {
    std::sort(outside.begin(), outside.end());
    summary.notes.push_back(std::to_string(outside.size()) + " estimate frame(s) not in the dataset (frames " +
                            std::to_string(ds_first) + ":" + std::to_string(ds_last) + "), e.g. frame " +
                            std::to_string(outside.front()) + "; skipped");
  }
  if (!estimates.empty() && est_by_frame.empty()) {
    summary.notes.push_back("no estimate lies in the dataset's frames");
  }
  if (options.ground_truth && ground_truth.empty()) summary.notes.push_back("the dataset has no ground truth");

  // Per-frame errors for the titles and the plot.
  std::map<int, double> error_by_frame;
  std::optional<EvaluationResult> evaluation;
  if (!est_by_frame.empty() && !ground_truth.empty()) {
    std::vector<FrameRecord> in_range_est, in_range_gt;
    for (const auto& [f, r] : est_by_frame) {
      if (f >= first && f <= last) in_range_est.push_back(*r);
    }
    for (const auto& [f, r] : gt_by_frame) {
      if (f >= first && f <= last) in_range_gt.push_back(*r);
    }
    EvaluationOptions eo;
    eo.correct_threshold_m = options.correct_threshold_m;
    evaluation = Evaluate(in_range_est, in_range_gt, eo);
    for (const FrameEvaluation& fe : evaluation->per_frame) error_by_frame[fe.frame] = fe.mean_cm;
    summary.mean_error_cm = evaluation->mean_cm;
  }

  const OverlayModels models = OverlayModels::ForDataset(dataset, options.estimate_shape, options.mesh_spacing);

  std::vector<int> frames;
  for (int f = first; f <= last; f += options.frame_step) frames.push_back(f);
  const int total = static_cast<int>(frames.size());

  cv::VideoWriter video;
  std::filesystem::path video_tmp, video_path = options.out_dir / "overlay.mp4";
  std::filesystem::create_directories(options.out_dir);
  bool video_failed = false;
  int done = 0;
  if (progress) progress(0, total);
  for (int f : frames) {
    const FrameRecord* gt = FindFrame(gt_by_frame, f);
    const FrameRecord* est = FindFrame(est_by_frame, f);
    std::string note;
    if (const auto it = error_by_frame.find(f); it != error_by_frame.end()) {
      char buf[64];
      if (std::isfinite(it->second)) {
        std::snprintf(buf, sizeof(buf), "pose error %.1f cm", it->second);
      } else {
        std::snprintf(buf, sizeof(buf), "no estimate matched");
      }
      note = buf;
    }
    const cv::Mat img = RenderFrameOverlay(dataset, f, gt, est, models, options.scale, note);
    if (done % options.png_step == 0) {
      const auto path = options.out_dir / FrameFileName(f);
      WriteImageFile(path, img);
      summary.written_files.push_back(path);
      ++summary.pngs_written;
    }
    ++summary.frames_rendered;
    if (options.video && !video_failed) {
      if (!video.isOpened()) {
        // Written beside the target and renamed at the end, so that a
        // reader never sees a half-written video.
        video_tmp = options.out_dir / "overlay.mp4.tmp.mp4";
        const double fps = info.fps / options.frame_step;
        video.open(video_tmp.string(), cv::VideoWriter::fourcc('m', 'p', '4', 'v'), fps, img.size());
        if (!video.isOpened()) {
          video_failed = true;
          summary.notes.push_back("could not open a video writer for " + video_path.string() +
                                  " (OpenCV without an MP4 encoder?); no video written");
        }
      }
      if (video.isOpened()) video.write(img);
    }
    ++done;
    if (progress) progress(done, total);
  }
  if (video.isOpened()) {
    video.release();
    std::error_code ec;
    std::filesystem::rename(video_tmp, video_path, ec);
    if (ec) {
      summary.notes.push_back("could not move the video into place: " + ec.message());
    } else {
      summary.video_written = true;
      summary.written_files.push_back(video_path);
    }
  }

  if (evaluation && evaluation->matched > 0) {
    PlotSeries s;
    s.label = "pose error (Q10)";
    for (const FrameEvaluation& fe : evaluation->per_frame) {
      s.x.push_back(fe.frame);
      s.y.push_back(fe.mean_cm);
    }
    PlotOptions po;
    po.width = 900;
    po.height = 420;
    char title[160];
    std::snprintf(title, sizeof(title), "pose error per frame: mean %.1f (std %.1f) cm, %.0f%% below %.0f cm",
                  evaluation->mean_cm, evaluation->std_cm, 100.0 * evaluation->correct_fraction,
                  evaluation->correct_threshold_cm);
    po.title = title;
    po.x_label = "frame";
    po.y_label = "pose error [cm]";
    po.threshold = options.correct_threshold_m * 100.0;
    char tl[64];
    std::snprintf(tl, sizeof(tl), "%.0f cm: correct", options.correct_threshold_m * 100.0);
    po.threshold_label = tl;
    po.x_min = first;
    po.x_max = std::max(last, first + 1);
    const auto path = options.out_dir / "error.png";
    WriteImageFile(path, DrawLinePlot({s}, po));
    summary.written_files.push_back(path);
    summary.error_plot_written = true;
  } else if (evaluation) {
    summary.notes.push_back("no estimate matched the ground truth; no error plot");
  }
  return summary;
}

const std::vector<std::pair<sq::Joint, sq::Joint>>& SkeletonEdges() {
  using J = sq::Joint;
  static const std::vector<std::pair<J, J>> kEdges = {
      {J::kNeckBase, J::kHead},          {J::kNeckBase, J::kLeftShoulder},
      {J::kLeftShoulder, J::kLeftElbow}, {J::kLeftElbow, J::kLeftWrist},
      {J::kNeckBase, J::kRightShoulder}, {J::kRightShoulder, J::kRightElbow},
      {J::kRightElbow, J::kRightWrist},  {J::kLeftHip, J::kLeftKnee},
      {J::kLeftKnee, J::kLeftAnkle},     {J::kRightHip, J::kRightKnee},
      {J::kRightKnee, J::kRightAnkle},   {J::kLeftHip, J::kRightHip}};
  return kEdges;
}

}  // namespace mvpose
