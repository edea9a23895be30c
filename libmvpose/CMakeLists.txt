# libmvpose: datasets, pre-processing, verifier cascade, pipeline, synthetic
# scenes, evaluation, overlays, demo.
set(MVPOSE_CANDIDATE_SOURCES
  src/atomic_file.cc
  src/demo.cc
  src/records.cc
  src/calibration.cc
  src/dataset.cc
  src/dataset_import.cc
  src/evaluation.cc
  src/overlay.cc
  src/plot.cc
  src/preprocess.cc
  src/carving.cc
  src/background.cc
  src/config.cc
  src/cascade.cc
  src/exemplar_verifier.cc
  src/render_verifier.cc
  src/pipeline.cc
  src/training.cc
  src/tracker.cc
  src/papf.cc
  src/adaptation.cc
  src/texture_cue.cc
  src/experiment.cc
  src/adaptation_experiment.cc
  src/optimisation_experiment.cc
  src/selection_experiment.cc
  src/synth/subject.cc
  src/synth/textures.cc
  src/synth/environment.cc
  src/synth/renderer.cc
  src/synth/generator.cc
)
mvpose_existing_sources(MVPOSE_SOURCES ${MVPOSE_CANDIDATE_SOURCES})
set(MVPOSE_MVPOSE_DEPS mvpose::superquadric)
foreach(layer exemplar adapt tracking)
  if(TARGET mvpose_${layer})
    list(APPEND MVPOSE_MVPOSE_DEPS mvpose::${layer})
  endif()
endforeach()
mvpose_add_library(NAME mvpose
  SOURCES ${MVPOSE_SOURCES}
  PUBLIC_LINK_LIBS ${MVPOSE_MVPOSE_DEPS} opencv_core
  PRIVATE_LINK_LIBS opencv_imgproc opencv_imgcodecs opencv_video opencv_videoio nlohmann_json::nlohmann_json TBB::tbb)
