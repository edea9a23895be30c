#include "mvpose/training.h"

#include <algorithm>
#include <chrono>
#include <deque>
#include <random>
#include <sstream>
#include <stdexcept>

#include "mvpose/exemplar/exemplar_renderer.h"
#include "mvpose/sq/metrics.h"
#include "mvpose/synth.h"

namespace mvpose {

std::vector<std::filesystem::path> MocapClips(const std::filesystem::path& shared_dir) {
  std::vector<std::filesystem::path> clips;
  if (shared_dir.empty()) return clips;
  const auto dir = shared_dir / "data" / "mocap";
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) return clips;
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir, ec))
    if (e.is_regular_file() && e.path().extension() == ".bvh") clips.push_back(e.path());
  std::sort(clips.begin(), clips.end());
  return clips;
}

bool TreeTrainingOptions::IsValid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  if (datasets.empty() && scenes < 1) return fail("scenes must be >= 1 without datasets");
  if (frames_per_scene < 2) return fail("frames_per_scene must be >= 2");
  if (frame_step < 1) return fail("frame_step must be >= 1");
  if (render_nontarget_per_frame < 1) return fail("render_nontarget_per_frame must be >= 1");
  if (render_target_per_frame < 0) return fail("render_target_per_frame must be >= 0");
  if (!(correct_distance > 0)) return fail("correct_distance must be > 0");
  std::string sub;
  if (!likelihood.IsValid(&sub)) return fail("likelihood: " + sub);
  return true;
}

std::string TreeTrainingReport::ToString() const {
  std::ostringstream s;
  s << "training data: " << frames << " frames, " << views << " views from " << sources.size() << " scene(s)\n";
  s << exemplar.ToString() << "\n";
  s << "rendering verification: " << render_target << " target / " << render_nontarget
    << " non-target scores (after local optimisation: " << render_optimised_targets << " / "
    << render_optimised_nontargets << "), p(+) = " << render_prior_target << "; mean O of the true poses "
    << render_truth_mean << ", of optimised targets " << render_optimised_target_mean << "\n";
  if (texture.fitted) s << texture.ToString() << "\n";
  else s << "texture classes: not learned (too few samples)\n";
  s << "training time " << seconds << " s";
  return s.str();
}

exemplar::DensitySet TrainRecognitionModel(RecognitionModel* model, const TreeTrainingOptions& options,
                                           TreeTrainingReport* report, const TrainingProgress& progress) {
  const auto t0 = std::chrono::steady_clock::now();
  std::string why;
  if (!options.IsValid(&why)) throw std::invalid_argument("tree training options: " + why);
  TreeTrainingReport rep;
  auto say = [&](const std::string& stage, int done, int total) {
    if (progress) progress(stage, done, total);
  };

  // 1. Training scenes.
  std::vector<std::filesystem::path> datasets = options.datasets;
  std::filesystem::path temp_dir;
  if (datasets.empty()) {
    std::filesystem::path root = options.work_dir;
    if (root.empty()) {
      temp_dir = std::filesystem::temp_directory_path() /
                 ("mvpose-training-" + std::to_string(std::random_device{}()));
      root = temp_dir;
    }
    std::filesystem::create_directories(root);
    const SceneSeries series{.frames = options.frames_per_scene,
                             .first_seed = options.first_seed,
                             .cameras = options.cameras,
                             .clutter = options.clutter,
                             .threads = options.threads,
                             .clips = MocapClips(options.shared_dir),
                             .clip_stride = 7,
                             .clip_offset = 0};
    for (int i = 0; i < options.scenes; ++i) {
      const SynthOptions so = series.Scene(i, root / ("scene" + std::to_string(i)));
      say("training scenes", i, options.scenes);
      GenerateScene(so);
      datasets.push_back(so.out_dir);
    }
    say("training scenes", options.scenes, options.scenes);
  }

  // 2. Training views: features and truth per view.
  std::deque<PersonFrame> frames;  // owns the views (stable addresses)
  std::vector<const PersonRecord*> frame_truth;
  std::vector<std::size_t> frame_dataset;  // per frame, the dataset it comes from
  std::deque<std::vector<FrameRecord>> truths;
  std::vector<exemplar::TrainingView> views;
  std::vector<std::unique_ptr<Recogniser>> recognisers;
  std::deque<Dataset> opened;
  for (std::size_t d = 0; d < datasets.size(); ++d) {
    opened.push_back(Dataset::Open(datasets[d]));
    const Dataset& ds = opened.back();
    truths.push_back(ds.LoadGroundTruth());
    const std::vector<FrameRecord>& gt = truths.back();
    if (gt.empty()) throw std::runtime_error(datasets[d].string() + ": no ground truth (groundtruth.jsonl) to train from");
    rep.sources.push_back(datasets[d].string());
    PipelineConfig config = options.config;
    config.preprocess.keep_colour_crop = true;  // texture classes
    recognisers.push_back(std::make_unique<Recogniser>(*model, ds.calibration(), config));
    Recogniser& rec = *recognisers.back();
    const DatasetInfo& info = ds.info();
    const auto load = [&](int f) { return ds.LoadFrame(f); };
    if (!options.use_true_masks) rec.Bootstrap(ds);
    for (int f = info.first_frame; f < info.first_frame + info.num_frames; ++f) {
      const std::vector<cv::Mat> images = load(f);
      // Every frame: keeps the background model learning.
      FramePreprocessing pre = PreprocessDatasetFrame(rec, ds, f, images, options.use_true_masks);
      if ((f - info.first_frame) % options.frame_step != 0) continue;
      const auto it = std::find_if(gt.begin(), gt.end(), [&](const FrameRecord& r) { return r.frame == f; });
      if (it == gt.end()) continue;
      for (const PersonBlob& blob : pre.blobs) {
        const PersonRecord* truth = NearestTruth(*it, blob.foot_point);
        if (!truth) continue;
        std::vector<PersonView> pv = rec.MakeViews(blob);
        if (pv.size() < 2) continue;
        frames.push_back(rec.MakePersonFrame(f, std::move(pv), blob));
        frame_truth.push_back(truth);
        frame_dataset.push_back(d);
        const PersonFrame& pf = frames.back();
        const sq::UpperBodyPose gt_pose(truth->full_pose.vector().head<sq::kUpperBodyPoseDim>());
        for (const PersonView& v : pf.views) {
          const Eigen::Vector3d torso = gt_pose.position();
          const Eigen::Vector3d ray = (torso - v.camera->center()).normalized();
          Eigen::Vector2d px;
          if (!v.ProjectScaled(torso, &px)) continue;
          exemplar::TrainingView tv;
          tv.features = &v.features;
          tv.true_key = model->pose_space->Snap(exemplar::WorldPoseToExemplar(gt_pose, ray));
          tv.true_location = cv::Point(static_cast<int>(std::lround(px.x())), static_cast<int>(std::lround(px.y())));
          views.push_back(tv);
        }
        ++rep.frames;
      }
    }
    say("training views", static_cast<int>(d) + 1, static_cast<int>(datasets.size()));
  }
  rep.views = static_cast<int>(views.size());

  // 3. Matching and selection likelihoods.
  exemplar::DensitySet set = exemplar::TrainLikelihoods(*model->tree, views, options.likelihood, &rep.exemplar, say);
  model->SetLikelihoods(set);

  // 4. Rendering-verification classes: O_c of the true pose (+) and of
  // cascade hypotheses further than correct_distance from it (-).
  std::vector<double> target, nontarget;
  double truth_sum = 0, optimised_target_sum = 0;
  std::int64_t truth_n = 0;
  std::int64_t hyps_total = 0, hyps_correct = 0;
  std::mt19937 rng(options.likelihood.seed + 5u);
  GeneratorOptions gen_options = options.config.generator;
  ExemplarHypothesisGenerator generator(gen_options);
  ExemplarVerifier exemplar_verifier(options.config.exemplar_verifier);
  RenderVerifier render(options.config.render_verifier, model->shape);
  // Texture classes: one sequence per training dataset (one person each).
  std::vector<std::vector<TextureTrainingFrame>> texture_sequences(datasets.size());
  for (std::size_t i = 0; i < frames.size(); ++i) {
    PersonFrame& pf = frames[i];
    pf.match_likelihoods = model->match ? &*model->match : nullptr;
    pf.selection_likelihoods = model->selection ? &*model->selection : nullptr;
    const sq::UpperBodyPose gt_pose(frame_truth[i]->full_pose.vector().head<sq::kUpperBodyPoseDim>());
    // O_c of poses in every view, scored in one parallel batch (one
    // ray-casting scene per worker, re-posed).
    auto score = [&](const std::vector<sq::UpperBodyPose>& poses) {
      std::vector<Hypothesis> batch(poses.size());
      for (std::size_t k = 0; k < poses.size(); ++k) batch[k].pose = poses[k];
      render.Score(pf, &batch);
      return batch;
    };
    const std::vector<Hypothesis> truth_scored = score({gt_pose});
    for (float o : truth_scored[0].render_scores) {
      target.push_back(o);
      truth_sum += o;
      ++truth_n;
    }
    std::vector<Hypothesis> hyps = generator.Generate(pf);
    exemplar_verifier.Verify(pf, &hyps);
    TextureTrainingFrame tf;
    tf.frame = &pf;
    tf.truth = gt_pose;
    for (const Hypothesis& h : hyps) tf.hypotheses.push_back(h.pose);
    texture_sequences[frame_dataset[i]].push_back(std::move(tf));
    const sq::PosedBody gt_body = sq::PoseBody(model->shape, gt_pose);
    auto is_correct = [&](const sq::UpperBodyPose& pose) {
      return sq::PoseDistance(sq::PoseBody(model->shape, pose), gt_body) < options.correct_distance;
    };
    std::vector<sq::UpperBodyPose> correct, wrong;
    for (const Hypothesis& h : hyps) {
      ++hyps_total;
      if (is_correct(h.pose)) {
        ++hyps_correct;
        correct.push_back(h.pose);
      } else {
        wrong.push_back(h.pose);
      }
    }
    // The best-ranked correct ones (the cascade keeps its order), random wrong ones.
    if (static_cast<int>(correct.size()) > options.render_target_per_frame)
      correct.resize(static_cast<std::size_t>(options.render_target_per_frame));
    std::shuffle(wrong.begin(), wrong.end(), rng);
    if (static_cast<int>(wrong.size()) > options.render_nontarget_per_frame)
      wrong.resize(static_cast<std::size_t>(options.render_nontarget_per_frame));
    for (const Hypothesis& h : score(correct))
      for (float o : h.render_scores) target.push_back(o);
    for (const Hypothesis& h : score(wrong))
      for (float o : h.render_scores) nontarget.push_back(o);
    if (options.render_optimised) {
      std::vector<sq::UpperBodyPose> poses{gt_pose};
      poses.insert(poses.end(), correct.begin(), correct.end());
      poses.insert(poses.end(), wrong.begin(), wrong.end());
      const Recogniser& rec = *recognisers[frame_dataset[i]];
      for (const Hypothesis& h : score(rec.OptimisePoses(pf, poses))) {
        const bool target_pose = is_correct(h.pose);
        for (float o : h.render_scores) {
          if (target_pose) {
            target.push_back(o);
            optimised_target_sum += o;
            ++rep.render_optimised_targets;
          } else {
            nontarget.push_back(o);
            ++rep.render_optimised_nontargets;
          }
        }
      }
    }
    say("verification classes", static_cast<int>(i) + 1, static_cast<int>(frames.size()));
  }
  if (target.size() >= 10 && nontarget.size() >= 10) {
    set.Set(RenderVerifier::kTargetDensity, exemplar::FitDensity(target, options.likelihood.histogram_bins));
    set.Set(RenderVerifier::kNonTargetDensity, exemplar::FitDensity(nontarget, options.likelihood.histogram_bins));
    const double prior = hyps_total > 0 ? static_cast<double>(hyps_correct) / static_cast<double>(hyps_total) : 0.01;
    rep.render_prior_target = std::clamp(prior, 1e-3, 0.5);
    std::ostringstream p;
    p.precision(10);
    p << rep.render_prior_target;
    set.provenance()[RenderVerifier::kPriorKey] = p.str();
  }
  say("texture classes", 0, 1);
  rep.texture = TrainTextureClasses(model->shape, texture_sequences, TextureClassOptions{}, &set);
  say("texture classes", 1, 1);
  rep.render_target = static_cast<std::int64_t>(target.size());
  if (truth_n > 0) rep.render_truth_mean = truth_sum / static_cast<double>(truth_n);
  if (rep.render_optimised_targets > 0)
    rep.render_optimised_target_mean = optimised_target_sum / static_cast<double>(rep.render_optimised_targets);
  rep.render_nontarget = static_cast<std::int64_t>(nontarget.size());
  std::ostringstream src;
  for (std::size_t d = 0; d < rep.sources.size(); ++d) src << (d ? ";" : "") << rep.sources[d];
  set.provenance()["training.sources"] = options.datasets.empty() ? "synthetic scenes, seeds " +
      std::to_string(options.first_seed) + ".." + std::to_string(options.first_seed + options.scenes - 1)
      : src.str();
  set.provenance()["training.frames"] = std::to_string(rep.frames);
  model->SetLikelihoods(set);

  if (!temp_dir.empty()) {
    std::error_code ec;
    std::filesystem::remove_all(temp_dir, ec);
  }
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (report) *report = rep;
  return set;
}

}  // namespace mvpose
