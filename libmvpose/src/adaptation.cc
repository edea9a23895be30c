#include "mvpose/adaptation.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdint>
#include <cmath>
#include <limits>
#include <map>
#include <set>
#include <stdexcept>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include "mvpose/adapt/anthropometry.h"
#include "mvpose/adapt/contour_objective.h"
#include "mvpose/adapt/texture_model.h"
#include "mvpose/exemplar/edge_point.h"
#include "mvpose/overlay.h"
#include "mvpose/plot.h"
#include "mvpose/sq/kinematics.h"
#include "mvpose/sq/metrics.h"
#include "mvpose/sq/superquadric.h"
#include "mvpose/tracking/inverse_kinematics.h"

namespace mvpose {
namespace {

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

bool Fail(std::string* why, const std::string& msg) {
  if (why != nullptr) *why = msg;
  return false;
}

std::string FrameRange(const Dataset& dataset) {
  const DatasetInfo& info = dataset.info();
  return std::to_string(info.first_frame) + ".." + std::to_string(info.first_frame + info.num_frames - 1);
}

bool InDataset(const Dataset& dataset, int frame) {
  const DatasetInfo& info = dataset.info();
  return frame >= info.first_frame && frame < info.first_frame + info.num_frames;
}

// Points of each part (primitive frame) for the projected bounding box:
// a coarse linear grid is enough for a region with a margin.
std::array<std::vector<Eigen::Vector3d>, sq::kNumPartTypes> OutlinePoints(const sq::BodyShape& shape) {
  std::array<std::vector<Eigen::Vector3d>, sq::kNumPartTypes> points;
  const sq::SurfaceSampling grid = sq::SampleLinearGrid(9, 12);
  for (int t = 0; t < sq::kNumPartTypes; ++t) {
    for (const Eigen::Vector2d& uv : grid.uv) points[t].push_back(sq::SurfacePoint(shape.parts[t], uv[0], uv[1]));
  }
  return points;
}

}  // namespace

// ---------------------------------------------------------------------------
// Legs

sq::FullBodyPose StandingPose(const sq::BodyShape& shape, const sq::UpperBodyPose& upper) {
  namespace pi = sq::pose_index;
  sq::FullBodyPose pose = upper.ToFullBody();
  struct Leg {
    int phi, theta, psi, knee;
    sq::Joint hip, ankle;
  };
  const Leg legs[] = {
      {pi::kLeftHipPhi, pi::kLeftHipTheta, pi::kLeftHipPsi, pi::kLeftKnee, sq::Joint::kLeftHip,
       sq::Joint::kLeftAnkle},
      {pi::kRightHipPhi, pi::kRightHipTheta, pi::kRightHipPsi, pi::kRightKnee, sq::Joint::kRightHip,
       sq::Joint::kRightAnkle},
  };
  const Eigen::Vector3d down(0, 0, -1);
  for (const Leg& leg : legs) {
    pose[leg.psi] = 0;
    pose[leg.knee] = 0;
    // Levenberg-Marquardt on (phi, theta): the residual is the leg's unit
    // direction minus straight down (3 residuals, so that hanging up is
    // not a solution); the damping also handles the Euler singularity at
    // theta = 0, where phi has no effect.
    auto residual = [&](const sq::FullBodyPose& p) {
      const sq::PosedBody body = sq::PoseBody(shape, p);
      return Eigen::Vector3d((body.JointOf(leg.ankle) - body.JointOf(leg.hip)).normalized() - down);
    };
    Eigen::Vector3d r = residual(pose);
    double lambda = 1e-3;
    for (int it = 0; it < 100 && r.norm() > 1e-8; ++it) {
      Eigen::Matrix<double, 3, 2> J;
      constexpr double kStep = 1e-7;
      for (int k = 0; k < 2; ++k) {
        sq::FullBodyPose q = pose;
        q[k == 0 ? leg.phi : leg.theta] += kStep;
        J.col(k) = (residual(q) - r) / kStep;
      }
      const Eigen::Matrix2d A = J.transpose() * J + lambda * Eigen::Matrix2d::Identity();
      const Eigen::Vector2d delta = -A.ldlt().solve(J.transpose() * r);
      sq::FullBodyPose q = pose;
      q[leg.phi] += delta[0];
      q[leg.theta] += delta[1];
      const Eigen::Vector3d rq = residual(q);
      if (rq.norm() < r.norm()) {
        pose = q;
        r = rq;
        lambda = std::max(lambda * 0.1, 1e-12);
      } else {
        lambda *= 10;
        if (lambda > 1e8) break;
      }
    }
  }
  pose.Canonicalize();
  return pose;
}

// ---------------------------------------------------------------------------
// Observations

bool AdaptationFrameOptions::IsValid(std::string* why) const {
  std::string w;
  if (!features.IsValid(&w)) return Fail(why, "features: " + w);
  if (!(std::isfinite(pixels_per_metre) && pixels_per_metre >= 0)) {
    return Fail(why, "pixels_per_metre must be >= 0 (0 = original images)");
  }
  if (!(std::isfinite(roi_margin) && roi_margin >= 0)) return Fail(why, "roi_margin must be >= 0");
  if (roi_margin_min_px < 0) return Fail(why, "roi_margin_min_px must be >= 0");
  if (!background.IsValid(&w)) return Fail(why, "background: " + w);
  if (!(std::isfinite(colour_blur_sigma) && colour_blur_sigma >= 0)) {
    return Fail(why, "colour_blur_sigma must be >= 0");
  }
  if (colour_box < 1) return Fail(why, "colour_box must be >= 1");
  if (outline_step < 0) return Fail(why, "outline_step must be >= 0 (0 = no outline)");
  if (!(std::isfinite(colour_scale) && colour_scale > 0)) return Fail(why, "colour_scale must be > 0");
  return true;
}

AdaptationFrameBuilder::AdaptationFrameBuilder(const Dataset& dataset, const sq::BodyShape& shape,
                                               const AdaptationFrameOptions& options)
    : dataset_(&dataset), shape_(shape), options_(options) {
  std::string why;
  if (!options_.IsValid(&why)) throw std::invalid_argument("AdaptationFrameBuilder: options: " + why);
  if (!shape_.IsValid(&why)) throw std::invalid_argument("AdaptationFrameBuilder: shape: " + why);
  outline_points_ = OutlinePoints(shape_);
  if (options_.use_true_masks) {
    if (!dataset.HasMasks()) {
      throw std::runtime_error("AdaptationFrameBuilder: " + dataset.dir().string() +
                               " has no true foreground masks (masks/)");
    }
    return;
  }
  background_ = std::make_unique<BackgroundModel>(dataset.NumCameras(), options_.background);
  const DatasetInfo& info = dataset.info();
  if (dataset.NumBackgroundFrames() > 0) {
    background_->BootstrapFromPlates([&](int k) { return dataset.LoadBackgroundFrame(k); },
                                     dataset.NumBackgroundFrames());
  } else {
    background_->Bootstrap([&](int f) { return dataset.LoadFrame(f); }, info.first_frame, info.num_frames);
  }
}

AdaptationFrameBuilder::~AdaptationFrameBuilder() = default;
AdaptationFrameBuilder::AdaptationFrameBuilder(AdaptationFrameBuilder&&) noexcept = default;
AdaptationFrameBuilder& AdaptationFrameBuilder::operator=(AdaptationFrameBuilder&&) noexcept = default;

adapt::AdaptationFrame AdaptationFrameBuilder::Build(int frame, const sq::FullBodyPose& pose, bool with_colour,
                                                     int* seen_views) const {
  const Dataset& dataset = *dataset_;
  if (!InDataset(dataset, frame)) {
    throw std::invalid_argument("AdaptationFrameBuilder::Build: frame " + std::to_string(frame) +
                                " is not in the dataset (frames " + FrameRange(dataset) + ")");
  }
  if (!pose.IsFinite()) {
    throw std::invalid_argument("AdaptationFrameBuilder::Build: the pose of frame " + std::to_string(frame) +
                                " is not finite");
  }
  with_colour = with_colour && options_.colour;
  const std::vector<cv::Mat> images = dataset.LoadFrame(frame);
  std::vector<cv::Mat> masks;
  if (options_.use_true_masks) {
    for (int c = 0; c < dataset.NumCameras(); ++c) masks.push_back(dataset.LoadMask(c, frame));
  } else {
    masks = background_->Classify(images);
  }
  const sq::PosedBody body = sq::PoseBody(shape_, pose);
  const Eigen::Vector3d torso = body.LocationOf(sq::Location::kTorsoCentre);

  adapt::AdaptationFrame out;
  out.frame = frame;
  out.pose = pose;
  if (seen_views != nullptr) *seen_views = 0;
  for (int c = 0; c < dataset.NumCameras(); ++c) {
    const sq::Camera& camera = dataset.calibration().cameras[c];
    // Unseen: a map without edges.
    out.views.emplace_back();
    out.views.back().distance = adapt::MakeDistanceMap(&camera, cv::Mat1b(1, 1, std::uint8_t{0}), cv::Point(0, 0),
                                                       1.0, options_.features.dt_truncation);
    double x0 = std::numeric_limits<double>::infinity(), y0 = x0, x1 = -x0, y1 = -x0;
    for (int p = 0; p < sq::kNumFullBodyParts; ++p) {
      const auto& pts = outline_points_[static_cast<int>(sq::TypeOf(static_cast<sq::Part>(p)))];
      for (const Eigen::Vector3d& X : pts) {
        Eigen::Vector2d px;
        if (!camera.Project(body.world_from_primitive[p] * X, &px)) continue;
        x0 = std::min(x0, px.x());
        y0 = std::min(y0, px.y());
        x1 = std::max(x1, px.x());
        y1 = std::max(y1, px.y());
      }
    }
    if (!(x1 >= x0 && y1 >= y0)) continue;  // behind the camera
    const double margin = std::max<double>(options_.roi_margin * std::max(x1 - x0, y1 - y0),
                                           options_.roi_margin_min_px);
    // Clamped to the image before the integer conversion.
    const double w = camera.width(), h = camera.height();
    const cv::Rect roi(cv::Point(static_cast<int>(std::floor(std::clamp(x0 - margin, 0.0, w))),
                                 static_cast<int>(std::floor(std::clamp(y0 - margin, 0.0, h)))),
                       cv::Point(static_cast<int>(std::ceil(std::clamp(x1 + margin, 0.0, w))),
                                 static_cast<int>(std::ceil(std::clamp(y1 + margin, 0.0, h)))));
    if (roi.width < 2 || roi.height < 2) continue;  // not seen

    double scale = 1;
    if (options_.pixels_per_metre > 0) {
      scale = std::clamp(options_.pixels_per_metre / PixelsPerMetre(camera, torso), 0.1, 4.0);
    }
    const ViewCrop crop = MakeScaledCrop(images[c], masks[c], roi, scale, with_colour);
    const exemplar::EdgeMap edges = exemplar::ExtractEdges(crop.grey, crop.mask, crop.scaled_roi, options_.features);
    const cv::Mat1b edge_mask = (edges.bins != exemplar::kNoEdge);
    adapt::AdaptationView& view = out.views.back();
    view.distance = adapt::MakeDistanceMap(&camera, edge_mask, crop.scaled_roi.tl(), scale,
                                           options_.features.dt_truncation);
    if (options_.outline_step > 0) {
      std::vector<std::vector<cv::Point>> contours;
      cv::findContours(crop.mask, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);  // OpenCV 4 leaves its input as it is
      for (const std::vector<cv::Point>& contour : contours)
        for (std::size_t k = 0; k < contour.size(); k += static_cast<std::size_t>(options_.outline_step))
          view.outline.emplace_back(static_cast<float>(contour[k].x), static_cast<float>(contour[k].y));
    }
    if (with_colour) {
      cv::Mat smooth = crop.colour;
      if (options_.colour_blur_sigma > 0) {
        cv::GaussianBlur(crop.colour, smooth, cv::Size(), options_.colour_blur_sigma);
      }
      view.colour = adapt::NormaliseColour(smooth, options_.colour_box) * options_.colour_scale;
    }
    if (seen_views != nullptr) ++*seen_views;
  }
  return out;
}

// ---------------------------------------------------------------------------
// Poses

PersonTrack ExtractPersonTrack(const Dataset& dataset, const std::vector<FrameRecord>& poses, int person_id,
                               const sq::BodyShape& shape, const std::string& source) {
  if (poses.empty()) throw std::runtime_error(source + ": no frame records");
  if (person_id < 0) {
    std::set<int> ids;
    for (const FrameRecord& r : poses)
      for (const PersonRecord& p : r.people) ids.insert(p.id);
    if (ids.empty()) throw std::runtime_error(source + ": no person in any frame");
    if (ids.size() > 1) {
      std::string list;
      for (int id : ids) list += (list.empty() ? "" : ", ") + std::to_string(id);
      throw std::runtime_error(source + ": several people (ids " + list + "); choose one person id");
    }
    person_id = *ids.begin();
  }
  std::vector<std::pair<int, const PersonRecord*>> found;
  for (const FrameRecord& r : poses) {
    for (const PersonRecord& p : r.people) {
      if (p.id != person_id) continue;
      if (!InDataset(dataset, r.frame)) {
        throw std::runtime_error(source + ": frame " + std::to_string(r.frame) + " is not in the dataset " +
                                 dataset.dir().string() + " (frames " + FrameRange(dataset) + ")");
      }
      if (p.pose_dim >= sq::kUpperBodyPoseDim) found.emplace_back(r.frame, &p);
    }
  }
  if (found.empty()) {
    throw std::runtime_error(source + ": person " + std::to_string(person_id) + " has no pose in any frame");
  }
  std::sort(found.begin(), found.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  PersonTrack track;
  track.person_id = person_id;
  for (const auto& [frame, p] : found) {
    track.frames.push_back(frame);
    const bool standing = p->pose_dim != sq::kFullBodyPoseDim;
    track.poses.push_back(standing ? StandingPose(shape, p->full_pose.UpperBody()) : p->full_pose);
    track.standing_legs.push_back(standing);
  }
  return track;
}

std::optional<sq::BodyShape> SubjectShapeOfPerson(const Dataset& dataset, int person_id) {
  const auto& subjects = dataset.info().subjects;
  if (person_id < 0 || person_id >= static_cast<int>(subjects.size())) return std::nullopt;
  if (!subjects[person_id].has_shape) return std::nullopt;
  return dataset.LoadSubjectShape(subjects[person_id].id);
}

sq::BodyShape RequireSubjectShape(const Dataset& dataset, int person_id) {
  const std::optional<sq::BodyShape> shape = SubjectShapeOfPerson(dataset, person_id);
  if (!shape)
    throw std::runtime_error(dataset.dir().string() + ": no subject shape of person " + std::to_string(person_id) +
                             " (shapes/<subject>.json; the experiment needs the true shape)");
  return *shape;
}

// ---------------------------------------------------------------------------
// The whole step

AdaptationObservations::AdaptationObservations(const Dataset& dataset, const sq::BodyShape& shape,
                                               const AdaptationFrameOptions& options)
    : dataset_(&dataset), shape_(shape), builder_(dataset, shape, options) {}

adapt::AdaptationFrame AdaptationObservations::Get(int frame, const sq::FullBodyPose& pose, bool with_colour,
                                                   int* seen_views) {
  const bool colour = with_colour && builder_.options().colour;
  const auto key = std::make_pair(frame, colour);
  auto it = entries_.find(key);
  if (it != entries_.end() && it->second.pose.vector() == pose.vector()) {
    ++hits_;
  } else {
    Entry e;
    e.pose = pose;
    e.frame = builder_.Build(frame, pose, colour, &e.seen_views);
    ++builds_;
    it = entries_.insert_or_assign(key, std::move(e)).first;
  }
  it->second.used = true;
  if (seen_views) *seen_views = it->second.seen_views;
  return it->second.frame;
}

void AdaptationObservations::DropUnused() {
  for (auto it = entries_.begin(); it != entries_.end();) {
    if (!it->second.used) {
      it = entries_.erase(it);
    } else {
      it->second.used = false;
      ++it;
    }
  }
}

AdaptResult AdaptDatasetShape(const Dataset& dataset, const std::vector<FrameRecord>& poses,
                              const AdaptOptions& options, const AdaptProgress& progress) {
  std::string why;
  if (!options.frames.IsValid(&why)) throw std::invalid_argument("AdaptDatasetShape: frames: " + why);
  if (!options.selection.IsValid(&why)) throw std::invalid_argument("AdaptDatasetShape: selection: " + why);
  if (!options.initial_shape.IsValid(&why)) throw std::invalid_argument("AdaptDatasetShape: initial_shape: " + why);
  AdaptationObservations observations(dataset, options.initial_shape, options.frames);
  return AdaptDatasetShape(observations, poses, options, progress);
}

AdaptResult AdaptDatasetShape(AdaptationObservations& observations, const std::vector<FrameRecord>& poses,
                              const AdaptOptions& options, const AdaptProgress& progress) {
  std::string why;
  if (!options.selection.IsValid(&why)) throw std::invalid_argument("AdaptDatasetShape: selection: " + why);
  if (!options.initial_shape.IsValid(&why)) throw std::invalid_argument("AdaptDatasetShape: initial_shape: " + why);
  if (options.max_candidate_frames < 0) {
    throw std::invalid_argument("AdaptDatasetShape: max_candidate_frames must be >= 0");
  }
  if (observations.shape().AsVector() != options.initial_shape.AsVector())
    throw std::invalid_argument("AdaptDatasetShape: the observations were built for another shape than initial_shape");
  const Dataset& dataset = observations.dataset();
  auto report = [&](const std::string& stage, int done, int total) {
    if (progress) progress(stage, done, total);
  };

  const PersonTrack track =
      ExtractPersonTrack(dataset, poses, options.person_id, options.initial_shape, options.poses_source);
  AdaptResult result;
  result.person_id = track.person_id;
  result.initial_shape = options.initial_shape;
  result.shape = options.initial_shape;

  // Candidates: all frames of the track, or an even subset.
  const int n_track = static_cast<int>(track.frames.size());
  std::vector<int> pick;
  if (options.max_candidate_frames > 0 && n_track > options.max_candidate_frames) {
    const int m = options.max_candidate_frames;
    for (int i = 0; i < m; ++i) pick.push_back(static_cast<int>((static_cast<long long>(i) * n_track) / m));
  } else {
    for (int i = 0; i < n_track; ++i) pick.push_back(i);
  }

  auto t0 = Clock::now();
  std::vector<adapt::AdaptationFrame> candidates;
  candidates.reserve(pick.size());
  for (std::size_t i = 0; i < pick.size(); ++i) {
    report("observations", static_cast<int>(i), static_cast<int>(pick.size()));
    result.candidate_frames.push_back(track.frames[pick[i]]);
    int seen = 0;
    candidates.push_back(
        observations.Get(track.frames[pick[i]], track.poses[pick[i]], /*with_colour=*/false, &seen));
    if (seen == 0) {
      throw std::runtime_error(options.poses_source + ": frame " + std::to_string(track.frames[pick[i]]) +
                               ": person " + std::to_string(track.person_id) + " is seen by no camera");
    }
  }
  report("observations", static_cast<int>(pick.size()), static_cast<int>(pick.size()));
  result.frames_seconds = Since(t0);

  t0 = Clock::now();
  report("frame selection", 0, 1);
  result.selection = adapt::SelectFrames(options.initial_shape, candidates, options.selection);
  report("frame selection", 1, 1);
  result.selection_seconds = Since(t0);

  std::vector<adapt::AdaptationFrame> selected;
  for (int k : result.selection.selected) {
    const int i = pick[k];
    result.selected_frames.push_back(track.frames[i]);
    result.initial_poses.push_back(track.poses[i]);
    if (observations.options().colour) {
      selected.push_back(observations.Get(track.frames[i], track.poses[i], /*with_colour=*/true));
    } else {
      selected.push_back(std::move(candidates[k]));
    }
    if (track.standing_legs[i]) ++result.upper_body_only;
  }
  candidates.clear();
  candidates.shrink_to_fit();
  observations.DropUnused();
  result.poses = result.initial_poses;

  t0 = Clock::now();
  const bool unchanged = !options.unchanged_selection.empty() && result.selected_frames == options.unchanged_selection;
  if (!options.select_only && !unchanged) {
    report("shape adaptation", 0, options.twins ? 2 : 1);
    adapt::ShapeAdaptationResult fit = adapt::AdaptShape(options.initial_shape, selected, options.shape);
    if (options.twins) {
      report("shape adaptation", 1, 2);
      // The same frames and observations (the regions hardly depend on the
      // turn), the poses turned.
      std::vector<adapt::AdaptationFrame> turned = selected;
      for (std::size_t i = 0; i < turned.size(); ++i) {
        const sq::FullBodyPose& p = result.initial_poses[i];
        turned[i].pose = track.standing_legs[pick[result.selection.selected[i]]]
                             ? StandingPose(options.initial_shape,
                                            tracking::TurnedTwin(options.initial_shape, p.UpperBody()))
                             : tracking::TurnedTwin(options.initial_shape, p);
      }
      adapt::ShapeAdaptationResult other = adapt::AdaptShape(options.initial_shape, turned, options.shape);
      if (other.objective_after < fit.objective_after) {
        std::swap(fit, other);
        result.turned = true;
        for (std::size_t i = 0; i < turned.size(); ++i) result.initial_poses[i] = turned[i].pose;
      }
      result.other_objective_after = other.objective_after;
    }
    result.shape = fit.shape;
    result.poses = fit.poses;
    result.objective_before = fit.objective_before;
    result.objective_after = fit.objective_after;
    result.iterations = fit.iterations;
    result.adapted = true;
    report("shape adaptation", options.twins ? 2 : 1, options.twins ? 2 : 1);
  }
  result.adaptation_seconds = Since(t0);

  if (const std::optional<sq::BodyShape> truth = SubjectShapeOfPerson(dataset, track.person_id)) {
    result.vertex_error_before_cm = 100 * sq::ModelVertexError(options.initial_shape, *truth);
    result.vertex_error_after_cm = 100 * sq::ModelVertexError(result.shape, *truth);
  }
  return result;
}

std::vector<std::filesystem::path> WriteAdaptationOverlays(const Dataset& dataset, const AdaptResult& result,
                                                           const std::filesystem::path& out_dir, int view_height) {
  const std::size_t n = result.selected_frames.size();
  if (result.initial_poses.size() != n || result.poses.size() != n)
    throw std::invalid_argument("WriteAdaptationOverlays: the result's poses do not match its selected frames");
  std::error_code ec;
  std::filesystem::create_directories(out_dir, ec);
  if (ec) throw std::runtime_error(out_dir.string() + ": cannot create the folder: " + ec.message());
  const OverlayModels truth_models = OverlayModels::ForDataset(dataset);
  sq::RaycasterOptions rc;
  rc.mesh_spacing = 0.01;
  const sq::Raycaster before_model(result.initial_shape, rc);
  const sq::Raycaster after_model(result.shape, rc);
  std::map<int, const FrameRecord*> truth_of;
  const std::vector<FrameRecord> truth = dataset.HasGroundTruth() ? dataset.LoadGroundTruth() : std::vector<FrameRecord>{};
  for (const FrameRecord& r : truth) truth_of[r.frame] = &r;
  std::vector<std::filesystem::path> written;
  for (std::size_t i = 0; i < n; ++i) {
    const int f = result.selected_frames[i];
    std::vector<OverlayLayer> layers;
    if (const auto it = truth_of.find(f); it != truth_of.end()) {
      OverlayLayer& l = layers.emplace_back();
      l.source = OverlaySource::kGroundTruth;
      l.marks = false;
      for (const PersonRecord& p : it->second->people) {
        l.people.push_back(p);
        l.models.push_back(&truth_models.ForGroundTruth(p.id));
      }
    }
    auto layer = [&](OverlaySource source, const sq::Raycaster& model, const sq::FullBodyPose& pose) {
      OverlayLayer& l = layers.emplace_back();
      l.source = source;
      l.marks = false;
      l.people.push_back(PersonRecord::FromModel(result.person_id, pose, sq::PoseBody(model.shape(), pose)));
      l.models.push_back(&model);
    };
    layer(OverlaySource::kBeforeAdaptation, before_model, result.initial_poses[i]);
    if (result.adapted) layer(OverlaySource::kAdapted, after_model, result.poses[i]);
    char note[48];
    std::snprintf(note, sizeof note, "(%zu of %zu)", i + 1, n);
    const std::filesystem::path path = out_dir / FrameFileName(f);
    WriteImageFile(path, RenderOverlayLayers(dataset, f, layers, 1.0, note, view_height));
    written.push_back(path);
  }
  return written;
}

std::string BodyDimensionsTable(const std::vector<std::pair<std::string, sq::BodyShape>>& shapes) {
  std::string out = "| body dimension (cm) |";
  std::string rule = "|---|";
  std::vector<adapt::AnthropometricVector> dims;
  for (const auto& [label, shape] : shapes) {
    out += " " + label + " |";
    rule += "---|";
    dims.push_back(adapt::AnthropometricDimensions(shape));
  }
  out += "\n" + rule + "\n";
  for (int d = 0; d < adapt::kNumAnthropometricDims; ++d) {
    out += "| " + std::string(adapt::AnthropometricDimensionName(d)) + " |";
    for (const adapt::AnthropometricVector& y : dims) {
      char cell[32];
      std::snprintf(cell, sizeof cell, " %.1f |", 100 * y[d]);
      out += cell;
    }
    out += "\n";
  }
  return out;
}

std::vector<FrameRecord> DominantPersonRecords(const std::vector<FrameRecord>& records) {
  std::map<int, int> count;
  for (const FrameRecord& r : records)
    for (const PersonRecord& p : r.people) ++count[p.id];
  int dominant = -1;
  for (const auto& [id, n] : count)
    if (dominant < 0 || n > count[dominant]) dominant = id;
  std::vector<FrameRecord> out;
  for (const FrameRecord& r : records) {
    if (r.people.empty()) continue;
    const PersonRecord* best = &r.people.front();
    for (const PersonRecord& p : r.people)
      if (p.id == dominant || (best->id != dominant && count[p.id] > count[best->id])) best = &p;
    FrameRecord one;
    one.frame = r.frame;
    one.people.push_back(*best);
    one.people.back().id = 0;
    out.push_back(std::move(one));
  }
  return out;
}

double CrowdedShare(const std::vector<FrameRecord>& records) {
  int with_people = 0, crowded = 0;
  for (const FrameRecord& r : records) {
    with_people += r.people.empty() ? 0 : 1;
    crowded += r.people.size() > 1 ? 1 : 0;
  }
  return with_people > 0 ? static_cast<double>(crowded) / with_people : 0.0;
}

RecognitionModel AdaptRecognitionModel(const RecognitionModel& model, const sq::BodyShape& shape,
                                       const adapt::TreeAdaptationOptions& options,
                                       adapt::TreeAdaptationReport* report,
                                       const adapt::TreeAdaptationProgress& progress) {
  if (!model.tree) throw std::invalid_argument("AdaptRecognitionModel: the model has no tree");
  auto tree = std::make_shared<exemplar::ExemplarTree>(
      exemplar::ExemplarTree::FromData(adapt::AdaptTree(*model.tree, shape, options, report, progress)));
  RecognitionModel adapted = RecognitionModel::FromTree(std::move(tree), shape);
  adapted.SetLikelihoods(model.likelihoods);
  return adapted;
}

}  // namespace mvpose
