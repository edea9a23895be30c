#include "mvpose/demo.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>
#include <stdexcept>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "mvpose/adaptation.h"
#include "mvpose/atomic_file.h"
#include "mvpose/overlay.h"
#include "mvpose/dataset.h"
#include "mvpose/sq/camera.h"
#include "mvpose/sq/metrics.h"
#include "mvpose/sq/raycaster.h"
#include "mvpose/sq/superquadric.h"

namespace mvpose {
namespace {

using Clock = std::chrono::steady_clock;
constexpr double kDeg = 3.14159265358979323846 / 180.0;

double MicrosSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::micro>(Clock::now() - t0).count();
}

// Runs f `repeats` times and returns the mean duration in microseconds.
template <typename F>
double TimeMicros(int repeats, F&& f) {
  const auto t0 = Clock::now();
  for (int i = 0; i < repeats; ++i) f();
  return MicrosSince(t0) / repeats;
}

// Lowest world z of the posed body's surface, from a coarse fixed grid.
double LowestSurfaceZ(const sq::BodyShape& shape, const sq::PosedBody& body) {
  static const sq::SurfaceSampling grid = sq::SampleLinearGrid(13, 16);
  double zmin = std::numeric_limits<double>::infinity();
  for (int i = 0; i < body.num_parts; ++i) {
    const auto part = static_cast<sq::Part>(i);
    const sq::SuperquadricParams& s = shape.OfPart(part);
    for (const Eigen::Vector2d& uv : grid.uv) {
      const Eigen::Vector3d p = body.WorldFromPrimitive(part) * sq::SurfacePoint(s, uv[0], uv[1]);
      zmin = std::min(zmin, p.z());
    }
  }
  return zmin;
}

// BGR colour of each part in the overlays.
cv::Scalar PartColour(int part) {
  static const cv::Scalar kColours[sq::kNumFullBodyParts] = {
      {60, 120, 220},  {80, 180, 230}, {90, 200, 250},  {60, 200, 60},  {40, 160, 40},
      {30, 120, 30},   {220, 120, 60}, {180, 90, 40},   {140, 70, 30},  {160, 80, 200},
      {130, 60, 170},  {100, 40, 140}, {200, 80, 160},  {170, 60, 130}, {140, 40, 100}};
  return kColours[part];
}

// Bounding box of the projected body (joints, locations and primitive
// extents) with a margin, clipped to the image.
sq::PixelRect ProjectedRoi(const sq::Camera& camera, const sq::BodyShape& shape,
                           const sq::PosedBody& body, int margin) {
  static const sq::SurfaceSampling grid = sq::SampleLinearGrid(9, 12);
  double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
  for (int i = 0; i < body.num_parts; ++i) {
    const auto part = static_cast<sq::Part>(i);
    for (const Eigen::Vector2d& uv : grid.uv) {
      const Eigen::Vector3d p =
          body.WorldFromPrimitive(part) * sq::SurfacePoint(shape.OfPart(part), uv[0], uv[1]);
      Eigen::Vector2d px;
      if (!camera.Project(p, &px)) continue;
      x0 = std::min(x0, px.x());
      y0 = std::min(y0, px.y());
      x1 = std::max(x1, px.x());
      y1 = std::max(y1, px.y());
    }
  }
  sq::PixelRect roi;
  if (x1 < x0) return roi;
  const int xa = std::max(0, static_cast<int>(std::floor(x0)) - margin);
  const int ya = std::max(0, static_cast<int>(std::floor(y0)) - margin);
  const int xb = std::min(camera.width(), static_cast<int>(std::ceil(x1)) + margin + 1);
  const int yb = std::min(camera.height(), static_cast<int>(std::ceil(y1)) + margin + 1);
  roi.x = xa;
  roi.y = ya;
  roi.width = std::max(0, xb - xa);
  roi.height = std::max(0, yb - ya);
  return roi;
}

cv::Mat DrawOverlay(const sq::Camera& camera, const sq::PosedBody& body,
                    const sq::Raycaster::Scene::RenderBuffers& render,
                    const std::vector<Eigen::Vector2i>& outline, const std::string& title) {
  cv::Mat img(camera.height(), camera.width(), CV_8UC3, cv::Scalar(40, 40, 40));
  // Ground grid (1 m spacing) for orientation.
  for (int k = -5; k <= 5; ++k) {
    for (int axis = 0; axis < 2; ++axis) {
      Eigen::Vector3d a(k, -5, 0), b(k, 5, 0);
      if (axis == 1) {
        a = Eigen::Vector3d(-5, k, 0);
        b = Eigen::Vector3d(5, k, 0);
      }
      // Clip the segment to the part in front of the camera by sampling.
      constexpr int kSteps = 40;
      for (int s = 0; s < kSteps; ++s) {
        const Eigen::Vector3d p = a + (b - a) * (double(s) / kSteps);
        const Eigen::Vector3d q = a + (b - a) * (double(s + 1) / kSteps);
        Eigen::Vector2d pp, qq;
        if (camera.Project(p, &pp) && camera.Project(q, &qq)) {
          cv::line(img, cv::Point2d(pp.x(), pp.y()), cv::Point2d(qq.x(), qq.y()),
                   cv::Scalar(80, 80, 80), 1, cv::LINE_AA);
        }
      }
    }
  }
  const sq::PixelRect& roi = render.part.roi;
  for (int y = 0; y < roi.height; ++y) {
    for (int x = 0; x < roi.width; ++x) {
      const int part = render.part.data[static_cast<size_t>(y) * roi.width + x];
      if (part < 0) continue;
      const cv::Scalar c = PartColour(part);
      img.at<cv::Vec3b>(roi.y + y, roi.x + x) =
          cv::Vec3b(static_cast<uchar>(c[0]), static_cast<uchar>(c[1]), static_cast<uchar>(c[2]));
    }
  }
  for (const Eigen::Vector2i& p : outline) {
    if (p.x() >= 0 && p.y() >= 0 && p.x() < img.cols && p.y() < img.rows) {
      img.at<cv::Vec3b>(p.y(), p.x()) = cv::Vec3b(255, 255, 255);
    }
  }
  for (const auto& [a, b] : SkeletonEdges()) {
    if (static_cast<int>(a) >= static_cast<int>(sq::Joint::kLeftHip) && body.num_parts < 15) continue;
    Eigen::Vector2d pa, pb;
    if (camera.Project(body.JointOf(a), &pa) && camera.Project(body.JointOf(b), &pb)) {
      cv::line(img, cv::Point2d(pa.x(), pa.y()), cv::Point2d(pb.x(), pb.y()),
               cv::Scalar(0, 230, 255), 1, cv::LINE_AA);
    }
  }
  for (int l = 0; l < sq::kNumLocations; ++l) {
    Eigen::Vector2d p;
    if (camera.Project(body.locations[l], &p)) {
      cv::circle(img, cv::Point2d(p.x(), p.y()), 3, cv::Scalar(0, 0, 255), -1, cv::LINE_AA);
    }
  }
  cv::putText(img, title, cv::Point(10, 24), cv::FONT_HERSHEY_SIMPLEX, 0.6,
              cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  return img;
}

// A fixed-size tile of the overlay around the person, for the contact sheet.
cv::Mat Thumbnail(const cv::Mat& overlay, const sq::PixelRect& roi, const std::string& title) {
  constexpr int kW = 200, kH = 300;
  const double cx = roi.x + roi.width / 2.0, cy = roi.y + roi.height / 2.0;
  const double half_h = std::max({roi.height * 0.6, roi.width * 0.6 * kH / kW, 60.0});
  const double half_w = half_h * kW / kH;
  cv::Mat padded;
  const int pad = static_cast<int>(std::ceil(half_h)) + 1;
  cv::copyMakeBorder(overlay, padded, pad, pad, pad, pad, cv::BORDER_CONSTANT, cv::Scalar(40, 40, 40));
  const cv::Rect crop(static_cast<int>(cx - half_w) + pad, static_cast<int>(cy - half_h) + pad,
                      static_cast<int>(2 * half_w), static_cast<int>(2 * half_h));
  cv::Mat tile;
  cv::resize(padded(crop & cv::Rect(0, 0, padded.cols, padded.rows)), tile, cv::Size(kW, kH), 0, 0,
             cv::INTER_AREA);
  cv::rectangle(tile, cv::Rect(0, 0, kW, 18), cv::Scalar(20, 20, 20), -1);
  cv::putText(tile, title, cv::Point(4, 13), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(255, 255, 255), 1,
              cv::LINE_AA);
  return tile;
}

void WritePng(const std::filesystem::path& path, const cv::Mat& img) {
  std::vector<uchar> bytes;
  if (!cv::imencode(".png", img, bytes)) throw std::runtime_error(path.string() + ": PNG encoding failed");
  WriteFileAtomically(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

nlohmann::json Vec3Json(const Eigen::Vector3d& v) { return {v.x(), v.y(), v.z()}; }

}  // namespace

bool DemoOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& msg) {
    if (why) *why = msg;
    return false;
  };
  if (out_dir.empty()) return fail("out_dir: must not be empty");
  if (!(mesh_spacing > 1e-3 && mesh_spacing < 0.2)) return fail("mesh_spacing: expected a value in (0.001, 0.2) m");
  if (timing_repeats < 1) return fail("timing_repeats: expected >= 1");
  if (scene) {
    if (scene_frames < 1 || scene_frames > 10000) return fail("scene_frames: expected 1 .. 10000");
    if (scene_width < 32 || scene_height < 32) return fail("scene size: expected at least 32 x 32 pixels");
    if (scene_overlay_step < 1) return fail("scene_overlay_step: expected >= 1");
    if (!(scene_overlay_scale >= 0.1 && scene_overlay_scale <= 4)) {
      return fail("scene_overlay_scale: expected 0.1 .. 4");
    }
    if (threads < 0) return fail("threads: expected >= 0");
  }
  if (track_frames < 0) return fail("track_frames: expected >= 0");
  if (papf_particles < 1) return fail("papf_particles: expected >= 1");
  return true;
}

std::vector<std::pair<std::string, sq::FullBodyPose>> DemoPoses(const sq::BodyShape& shape) {
  namespace pi = sq::pose_index;
  std::vector<std::pair<std::string, sq::FullBodyPose>> poses;
  auto add = [&](const std::string& name, sq::FullBodyPose p) {
    // Stand on the ground: shift the root so the lowest surface point is at z = 0.
    p.set_position(Eigen::Vector3d::Zero());
    const double zmin = LowestSurfaceZ(shape, sq::PoseBody(shape, p));
    p.set_position(Eigen::Vector3d(0, 0, -zmin));
    poses.emplace_back(name, p);
  };
  add("t_pose", sq::FullBodyPose::Canonical());

  sq::FullBodyPose relaxed = sq::FullBodyPose::Canonical();
  relaxed[pi::kTorsoPsi] = 30 * kDeg;
  relaxed[pi::kLeftShoulderTheta] = 20 * kDeg;
  relaxed[pi::kRightShoulderTheta] = 20 * kDeg;
  relaxed[pi::kLeftElbow] = 20 * kDeg;
  relaxed[pi::kRightElbow] = 20 * kDeg;
  add("relaxed", relaxed);

  sq::FullBodyPose wave = sq::FullBodyPose::Canonical();
  wave[pi::kTorsoPsi] = -60 * kDeg;
  wave[pi::kRightShoulderTheta] = 140 * kDeg;
  wave[pi::kRightShoulderPhi] = 20 * kDeg;
  wave[pi::kRightElbow] = 70 * kDeg;
  wave[pi::kLeftShoulderTheta] = 15 * kDeg;
  wave[pi::kHeadPsi] = 20 * kDeg;
  add("wave", wave);

  sq::FullBodyPose point = sq::FullBodyPose::Canonical();
  point[pi::kTorsoPsi] = 150 * kDeg;
  point[pi::kLeftShoulderPhi] = 90 * kDeg;
  point[pi::kLeftShoulderTheta] = 90 * kDeg;
  point[pi::kRightShoulderTheta] = 20 * kDeg;
  point[pi::kRightElbow] = 30 * kDeg;
  point[pi::kHeadPhi] = -20 * kDeg;
  add("point", point);

  sq::FullBodyPose lean = sq::FullBodyPose::Canonical();
  lean[pi::kTorsoPhi] = 80 * kDeg;
  lean[pi::kTorsoTheta] = 95 * kDeg;
  lean[pi::kTorsoPsi] = -120 * kDeg;
  lean[pi::kLeftShoulderPhi] = 60 * kDeg;
  lean[pi::kLeftShoulderTheta] = 60 * kDeg;
  lean[pi::kLeftElbow] = 100 * kDeg;
  lean[pi::kRightShoulderPhi] = 100 * kDeg;
  lean[pi::kRightShoulderTheta] = 70 * kDeg;
  lean[pi::kRightElbow] = 110 * kDeg;
  lean[pi::kLeftHipTheta] = 20 * kDeg;
  lean[pi::kLeftKnee] = 30 * kDeg;
  add("gesture", lean);
  return poses;
}

DemoSummary RunDemo(const DemoOptions& options,
                    const std::function<void(const std::string&)>& progress) {
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("demo options: " + why);
  auto say = [&](const std::string& msg) {
    if (progress) progress(msg);
  };

  DemoSummary summary;
  const sq::BodyShape shape = sq::BodyShape::Generic();
  const std::vector<sq::Camera> cameras = sq::ReferenceRig();

  say("building part meshes and BVHs (spacing " + std::to_string(options.mesh_spacing) + " m)");
  sq::RaycasterOptions rc_options;
  rc_options.mesh_spacing = options.mesh_spacing;
  const auto t_build = Clock::now();
  const sq::Raycaster raycaster(shape, rc_options);
  summary.raycaster_build_ms = MicrosSince(t_build) / 1000.0;
  summary.mesh_triangles = raycaster.NumTriangles();
  auto scene = raycaster.NewScene();

  const auto poses = DemoPoses(shape);
  std::vector<cv::Mat> thumbnails;
  nlohmann::json json_poses = nlohmann::json::array();
  for (size_t pi_ = 0; pi_ < poses.size(); ++pi_) {
    const auto& [name, pose] = poses[pi_];
    say("pose " + std::to_string(pi_ + 1) + "/" + std::to_string(poses.size()) + ": " + name);
    DemoPoseResult result;
    result.name = name;
    result.pose = pose;
    result.body = sq::PoseBody(shape, pose);
    result.pose_update_us = TimeMicros(options.timing_repeats, [&] {
      const sq::PosedBody b = sq::PoseBody(shape, pose);
      scene->SetPose(b);
    });

    // Visibility queries: points on the body surface (a fixed grid per part).
    std::vector<Eigen::Vector3d> query_points;
    {
      static const sq::SurfaceSampling grid = sq::SampleLinearGrid(7, 8);
      for (int i = 0; i < result.body.num_parts; ++i) {
        const auto part = static_cast<sq::Part>(i);
        for (const Eigen::Vector2d& uv : grid.uv) {
          query_points.push_back(result.body.WorldFromPrimitive(part) *
                                 sq::SurfacePoint(shape.OfPart(part), uv[0], uv[1]));
        }
      }
    }
    for (size_t ci = 0; ci < cameras.size(); ++ci) {
      const sq::Camera& cam = cameras[ci];
      const sq::View view = sq::View::Perspective(cam);
      DemoViewResult vr;
      vr.camera = cam.name();
      const sq::PixelRect full{0, 0, cam.width(), cam.height()};
      const sq::PixelRect roi = ProjectedRoi(cam, shape, result.body, 4);
      vr.roi = Eigen::Vector4i(roi.x, roi.y, roi.width, roi.height);

      sq::RoiImage<uint8_t> silhouette;
      vr.silhouette_full_image_us = TimeMicros(std::max(1, options.timing_repeats / 10),
                                               [&] { silhouette = scene->Silhouette(view, full); });
      vr.silhouette_pixels = static_cast<int>(
          std::count_if(silhouette.data.begin(), silhouette.data.end(), [](uint8_t v) { return v != 0; }));
      std::vector<Eigen::Vector2i> outline;
      vr.outline_roi_us = TimeMicros(options.timing_repeats, [&] { outline = scene->Outline(view, roi); });
      vr.outline_pixels = static_cast<int>(outline.size());
      sq::Raycaster::Scene::RenderBuffers render;
      vr.render_roi_us = TimeMicros(options.timing_repeats, [&] { render = scene->Render(view, roi); });
      std::vector<uint8_t> visible;
      vr.visibility_us = TimeMicros(options.timing_repeats,
                                    [&] { visible = scene->Visible(cam, query_points, 2e-3); });
      vr.visibility_points = static_cast<int>(query_points.size());
      vr.visible_points = static_cast<int>(std::count(visible.begin(), visible.end(), uint8_t{1}));

      if (options.write_images) {
        const cv::Mat overlay = DrawOverlay(cam, result.body, render, outline, name + " / " + cam.name());
        const auto path = options.out_dir / (name + "_" + cam.name() + ".png");
        WritePng(path, overlay);
        summary.written_files.push_back(path);
        thumbnails.push_back(Thumbnail(overlay, roi, name + " / " + cam.name()));
      }
      result.views.push_back(vr);
    }

    nlohmann::json jp;
    jp["name"] = name;
    jp["pose"] = std::vector<double>(pose.vector().data(), pose.vector().data() + pose.vector().size());
    jp["pose_update_us"] = result.pose_update_us;
    for (int l = 0; l < sq::kNumLocations; ++l) {
      jp["locations"][std::string(sq::Name(static_cast<sq::Location>(l)))] = Vec3Json(result.body.locations[l]);
    }
    for (int j = 0; j < sq::kNumJoints; ++j) {
      jp["joints"][std::string(sq::Name(static_cast<sq::Joint>(j)))] = Vec3Json(result.body.joints[j]);
    }
    for (const DemoViewResult& vr : result.views) {
      jp["views"].push_back({{"camera", vr.camera},
                             {"roi", {vr.roi[0], vr.roi[1], vr.roi[2], vr.roi[3]}},
                             {"silhouette_pixels", vr.silhouette_pixels},
                             {"outline_pixels", vr.outline_pixels},
                             {"silhouette_full_image_us", vr.silhouette_full_image_us},
                             {"outline_roi_us", vr.outline_roi_us},
                             {"render_roi_us", vr.render_roi_us},
                             {"visibility_us", vr.visibility_us},
                             {"visibility_points", vr.visibility_points},
                             {"visible_points", vr.visible_points}});
    }
    json_poses.push_back(jp);
    summary.poses.push_back(std::move(result));
  }

  if (options.write_images && !thumbnails.empty()) {
    // Contact sheet: one row per camera, one column per pose.
    const int num_cams = static_cast<int>(cameras.size());
    const int num_poses = static_cast<int>(thumbnails.size()) / num_cams;
    std::vector<cv::Mat> rows;
    for (int c = 0; c < num_cams; ++c) {
      std::vector<cv::Mat> row;
      for (int p = 0; p < num_poses; ++p) row.push_back(thumbnails[p * num_cams + c]);
      cv::Mat joined;
      cv::hconcat(row, joined);
      rows.push_back(joined);
    }
    cv::Mat sheet;
    cv::vconcat(rows, sheet);
    const auto path = options.out_dir / "overview.png";
    WritePng(path, sheet);
    summary.written_files.push_back(path);
  }

  nlohmann::json j;
  j["format"] = "mvpose.demo_summary";
  j["version"] = 1;
  j["units"] = "m, rad, us";
  j["body_shape"] = "generic";
  j["mesh_spacing_m"] = options.mesh_spacing;
  j["mesh_triangles"] = summary.mesh_triangles;
  j["raycaster_build_ms"] = summary.raycaster_build_ms;
  for (const sq::Camera& cam : cameras) {
    j["cameras"].push_back({{"name", cam.name()}, {"width", cam.width()}, {"height", cam.height()},
                            {"center", Vec3Json(cam.center())}});
  }
  j["poses"] = json_poses;
  const auto summary_path = options.out_dir / "summary.json";
  WriteFileAtomically(summary_path, j.dump(2) + "\n");
  summary.written_files.push_back(summary_path);

  if (options.scene) {
    SynthOptions synth;
    synth.out_dir = options.out_dir / "scene";
    synth.frames = options.scene_frames;
    synth.width = options.scene_width;
    synth.height = options.scene_height;
    synth.overwrite = true;  // the demo's own folder, rewritten on every run
    synth.threads = options.threads;
    say("generating a synthetic scene of " + std::to_string(synth.frames) + " frames at " +
        std::to_string(synth.width) + "x" + std::to_string(synth.height) + " into " + synth.out_dir.string());
    std::string last_stage;
    summary.scene = GenerateScene(synth, [&](const std::string& stage, int done, int total) {
      // One line per stage and every quarter, not one per frame.
      const int step = std::max(1, total / 4);
      if (stage != last_stage || done == total || done % step == 0) {
        say("  " + stage + " " + std::to_string(done) + "/" + std::to_string(total));
        last_stage = stage;
      }
    });
    summary.has_scene = true;
    summary.written_files.insert(summary.written_files.end(), summary.scene.written_files.begin(),
                                 summary.scene.written_files.end());

    say("drawing the scene's ground truth into " + (options.out_dir / "scene-overlays").string());
    const auto t_overlay = Clock::now();
    RenderOptions render;
    render.out_dir = options.out_dir / "scene-overlays";
    render.png_step = options.scene_overlay_step;
    render.video = options.scene_video;
    render.scale = options.scene_overlay_scale;
    // Remove the frame images of an earlier run with other settings.
    std::error_code ec;
    std::filesystem::remove_all(render.out_dir, ec);
    summary.scene_overlays = RenderOverlays(Dataset::Open(synth.out_dir), {}, render);
    summary.scene_overlay_seconds = MicrosSince(t_overlay) / 1e6;
    summary.written_files.insert(summary.written_files.end(), summary.scene_overlays.written_files.begin(),
                                 summary.scene_overlays.written_files.end());
  }
  if (options.scene && options.recover) {
    const auto t_rec = Clock::now();
    const sq::BodyShape generic = sq::BodyShape::Generic();
    std::filesystem::path tree_path = options.tree;
    if (tree_path.empty()) {
      tree_path = options.out_dir / "tree" / "tiny.tree";
      if (!std::filesystem::exists(tree_path) ||
          !std::filesystem::exists(RecognitionModel::LikelihoodsPathFor(tree_path))) {
        say("building a tiny exemplar tree into " + tree_path.string() + " (cached for the next run)");
        std::filesystem::create_directories(tree_path.parent_path());
        exemplar::TreeBuildOptions build = exemplar::TreeBuildOptions::Preset("tiny");
        build.threads = options.threads;
        exemplar::ExemplarTree::Write(tree_path, exemplar::BuildTree(generic, build));
        RecognitionModel model = RecognitionModel::Load(tree_path, generic);
        TreeTrainingOptions train;
        train.scenes = options.train_scenes;
        train.frames_per_scene = options.train_frames;
        train.work_dir = options.out_dir / "tree" / "training";
        train.threads = options.threads;
        say("learning its likelihoods on " + std::to_string(train.scenes) + " synthetic training scenes");
        std::string last;
        const exemplar::DensitySet set = TrainRecognitionModel(&model, train, &summary.training,
                                                               [&](const std::string& stage, int, int) {
                                                                 if (stage != last) say("  " + stage);
                                                                 last = stage;
                                                               });
        set.Write(RecognitionModel::LikelihoodsPathFor(tree_path));
        summary.trained = true;
        std::error_code ec;
        std::filesystem::remove_all(train.work_dir, ec);
      }
    }
    const RecognitionModel model = RecognitionModel::Load(tree_path, generic);
    summary.tree_description = model.Describe();
    const Dataset scene_data = Dataset::Open(options.out_dir / "scene");
    RunOptions run;
    run.out = options.out_dir / "poses.jsonl";
    run.frame_step = options.recover_step;
    run.mode = RunOptions::Mode::kSingle;  // every recover_step-th frame on its own
    run.stage_report_k = {1, 10, 50};
    say("recovering the poses of every " + std::to_string(options.recover_step) + "th frame of the scene");
    summary.run = RunDataset(scene_data, model, run, [&](int done, int total) {
      if (done == total || done % std::max(1, total / 4) == 0)
        say("  frames " + std::to_string(done) + "/" + std::to_string(total));
    });
    // Against the truth of the recovered frames only.
    std::vector<FrameRecord> truth;
    for (const FrameRecord& r : scene_data.LoadGroundTruth())
      if ((r.frame - scene_data.info().first_frame) % options.recover_step == 0) truth.push_back(r);
    summary.evaluation = Evaluate(ReadFrameRecords(run.out), truth, EvaluationOptions{});
    summary.written_files.push_back(run.out);
    RenderOptions render;
    render.out_dir = options.out_dir / "recovery-overlays";
    render.png_step = options.recover_step;
    render.video = false;
    render.scale = options.scene_overlay_scale;
    std::error_code ec;
    std::filesystem::remove_all(render.out_dir, ec);
    const RenderSummary rs = RenderOverlays(scene_data, ReadFrameRecords(run.out), render);
    summary.written_files.insert(summary.written_files.end(), rs.written_files.begin(), rs.written_files.end());
    summary.has_recovery = true;
    summary.recovery_seconds = MicrosSince(t_rec) / 1e6;

    if (options.track_frames > 0) {
      const int n = std::min(options.track_frames, scene_data.info().num_frames);
      const auto t_track = Clock::now();
      RunOptions track;
      track.out = options.out_dir / "poses-tracked.jsonl";
      track.detections_only_out = options.out_dir / "poses-detections.jsonl";
      track.num_frames = n;
      track.mode = RunOptions::Mode::kTrack;
      // Fewer hypotheses per stage (and states and predictions) than the
      // reference values, for the demo's time.
      track.config.Set("select.max_candidates", "5000");
      track.config.Set("verify_exemplar.max_keep", "600");
      track.config.Set("verify_render.max_keep", "300");
      track.config.Set("optimise.top", "20");
      track.config.Set("tracker.states_per_frame", "300");
      track.config.Set("tracker.predictions", "150");
      track.config.Set("tracker.trajectories", "200");
      say("tracking the first " + std::to_string(n) + " frames (detections only and detections + predictions)");
      RunDataset(scene_data, model, track, [&](int done, int total) {
        if (done == total || done % std::max(1, total / 4) == 0)
          say("  frames " + std::to_string(done) + "/" + std::to_string(total));
      });
      summary.tracking_seconds = MicrosSince(t_track) / 1e6;
      std::vector<FrameRecord> track_truth;
      for (const FrameRecord& r : scene_data.LoadGroundTruth())
        if (r.frame - scene_data.info().first_frame < n) track_truth.push_back(r);
      summary.track_detections = Evaluate(ReadFrameRecords(track.detections_only_out), track_truth, {});
      summary.track_predictions = Evaluate(ReadFrameRecords(track.out), track_truth, {});
      summary.written_files.push_back(track.out);
      summary.written_files.push_back(track.detections_only_out);

      const auto t_papf = Clock::now();
      PapfRunOptions papf;
      papf.out = options.out_dir / "poses-papf.jsonl";
      papf.num_frames = n;
      papf.papf.particles = options.papf_particles;
      say("the PAPF baseline on the same frames (" + std::to_string(options.papf_particles) +
          " particles x 4 layers, started from the ground truth)");
      RunPapf(scene_data, model, papf);
      summary.papf_seconds = MicrosSince(t_papf) / 1e6;
      summary.track_papf = Evaluate(ReadFrameRecords(papf.out), track_truth, {});
      summary.written_files.push_back(papf.out);
      summary.has_tracking = true;

      const std::optional<sq::BodyShape> subject = SubjectShapeOfPerson(scene_data, 0);
      if (options.adapt && subject) {
        // Steps 2 and 3: adapt the shape to the tracked poses, track again.
        const auto t_adapt = Clock::now();
        AdaptOptions adapt;
        adapt.person_id = 0;
        adapt.selection.num_frames = std::min(options.adapt_frames, n);
        adapt.poses_source = track.out.string();
        say("adapting the body shape to the tracked poses (" + std::to_string(adapt.selection.num_frames) +
            " selected frames)");
        const AdaptResult adapted =
            AdaptDatasetShape(scene_data, DominantPersonRecords(ReadFrameRecords(track.out)), adapt);
        const std::filesystem::path shape_file = options.out_dir / "shape.json";
        sq::WriteBodyShape(shape_file, adapted.shape);
        summary.written_files.push_back(shape_file);
        for (const std::filesystem::path& f :
             WriteAdaptationOverlays(scene_data, adapted, options.out_dir / "adaptation-overlays", 320))
          summary.written_files.push_back(f);
        adapt::TreeAdaptationOptions tree_options;
        tree_options.method = adapt::TreeAdaptationOptions::Method::kRerender;
        tree_options.check_nodes = 0;
        const RecognitionModel adapted_model = AdaptRecognitionModel(model, adapted.shape, tree_options);
        summary.adapt_seconds = MicrosSince(t_adapt) / 1e6;
        summary.adapt_selected_frames = adapted.selected_frames;
        summary.vertex_error_generic_cm = 100 * sq::ModelVertexError(model.shape, *subject);
        summary.vertex_error_adapted_cm = 100 * sq::ModelVertexError(adapted.shape, *subject);

        const auto t_again = Clock::now();
        RunOptions again = track;
        again.out = options.out_dir / "poses-adapted.jsonl";
        again.detections_only_out.clear();
        say("tracking the same frames again with the adapted shape (tree re-rendered for it)");
        RunDataset(scene_data, adapted_model, again, [&](int done, int total) {
          if (done == total || done % std::max(1, total / 4) == 0)
            say("  frames " + std::to_string(done) + "/" + std::to_string(total));
        });
        summary.adapted_tracking_seconds = MicrosSince(t_again) / 1e6;
        summary.track_adapted = Evaluate(ReadFrameRecords(again.out), track_truth, {});
        summary.written_files.push_back(again.out);
        summary.has_adaptation = true;
      }
    }
  }
  return summary;
}

std::string DemoSummary::Report() const {
  std::ostringstream os;
  char line[256];
  std::snprintf(line, sizeof(line), "generic body: %d triangles, raycaster built in %.1f ms\n",
                mesh_triangles, raycaster_build_ms);
  os << line;
  for (const DemoPoseResult& p : poses) {
    std::snprintf(line, sizeof(line), "\npose %-10s  pose update %.1f us\n", p.name.c_str(), p.pose_update_us);
    os << line;
    os << "  location            x [m]    y [m]    z [m]\n";
    for (int l = 0; l < sq::kNumLocations; ++l) {
      const Eigen::Vector3d& v = p.body.locations[l];
      std::snprintf(line, sizeof(line), "  %-16s %8.3f %8.3f %8.3f\n",
                    std::string(sq::Name(static_cast<sq::Location>(l))).c_str(), v.x(), v.y(), v.z());
      os << line;
    }
    os << "  camera   silhouette px  outline px  full image [us]  outline ROI [us]  render ROI [us]  "
          "visibility [us]  visible surface pts\n";
    for (const DemoViewResult& v : p.views) {
      std::snprintf(line, sizeof(line), "  %-8s %13d %11d %16.1f %17.1f %16.1f %16.1f %9d/%d\n",
                    v.camera.c_str(), v.silhouette_pixels, v.outline_pixels, v.silhouette_full_image_us,
                    v.outline_roi_us, v.render_roi_us, v.visibility_us, v.visible_points,
                    v.visibility_points);
      os << line;
    }
  }
  if (has_scene) {
    os << "\n" << scene.ToString();
    if (scene.ToString().empty() || scene.ToString().back() != '\n') os << "\n";
    std::snprintf(line, sizeof(line), "ground-truth overlays: %d frames drawn in %.1f s, %d PNGs%s in %s\n",
                  scene_overlays.frames_rendered, scene_overlay_seconds, scene_overlays.pngs_written,
                  scene_overlays.video_written ? " and overlay.mp4" : "",
                  (scene.out_dir.parent_path() / "scene-overlays").string().c_str());
    os << line;
    for (const std::string& n : scene_overlays.notes) os << "  note: " << n << "\n";
  }
  if (has_recovery) {
    os << "\npose recovery (" << tree_description << ")\n";
    if (trained) os << training.ToString() << "\n";
    os << run.ToString() << run.stages.ToTable() << "\n" << evaluation.ToTable();
    std::snprintf(line, sizeof(line), "recovery took %.1f s\n", recovery_seconds);
    os << line;
  }
  if (has_tracking) {
    os << "\ntracking (first " << track_predictions.frames << " frames; pose error, mean (std) cm):\n";
    auto row = [&](const char* name, const EvaluationResult& e, double seconds) {
      std::snprintf(line, sizeof(line), "  %-28s %6.1f (%4.1f)   %d of %d frames matched   %.0f s\n", name,
                    e.mean_cm, e.std_cm, e.matched, e.frames, seconds);
      os << line;
    };
    row("detections only", track_detections, tracking_seconds);
    row("detections + predictions", track_predictions, tracking_seconds);
    row("PAPF (ground-truth start)", track_papf, papf_seconds);
    os << "  (detections only and with predictions come from one run; the time is that run's)\n";
  }
  if (has_adaptation) {
    os << "\nthe three-step procedure (recover with the generic model, adapt, recover again):\n";
    os << "  frames selected:";
    for (int f : adapt_selected_frames) os << " " << f;
    std::snprintf(line, sizeof(line),
                  "\n  model vertex error to the subject: generic %.2f cm, adapted %.2f cm (adaptation %.1f s)\n",
                  vertex_error_generic_cm, vertex_error_adapted_cm, adapt_seconds);
    os << line;
    std::snprintf(line, sizeof(line), "  %-28s %6.1f (%4.1f)   %d of %d frames matched   %.0f s\n",
                  "tracked, generic shape", track_predictions.mean_cm, track_predictions.std_cm,
                  track_predictions.matched, track_predictions.frames, tracking_seconds);
    os << line;
    std::snprintf(line, sizeof(line), "  %-28s %6.1f (%4.1f)   %d of %d frames matched   %.0f s\n",
                  "tracked, adapted shape", track_adapted.mean_cm, track_adapted.std_cm, track_adapted.matched,
                  track_adapted.frames, adapted_tracking_seconds);
    os << line;
  }
  return os.str();
}

}  // namespace mvpose
