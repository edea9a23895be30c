# libexemplar: oriented edge features and chamfer matching, the discretised
# pose space, orthographic exemplars, the hybrid exemplar tree and its file,
# hierarchical Bayesian matching and 3D pose selection (method/exemplar.md).
set(MVPOSE_EXEMPLAR_CANDIDATE_SOURCES
  src/features.cc
  src/chamfer.cc
  src/pose_space.cc
  src/exemplar_renderer.cc
  src/clustering.cc
  src/distributions.cc
  src/tree_file.cc
  src/tree_builder.cc
  src/matcher.cc
  src/pose_selection.cc
  src/likelihood_training.cc
)
mvpose_existing_sources(MVPOSE_EXEMPLAR_SOURCES ${MVPOSE_EXEMPLAR_CANDIDATE_SOURCES})
if(MVPOSE_EXEMPLAR_SOURCES)
  mvpose_add_library(NAME exemplar
    SOURCES ${MVPOSE_EXEMPLAR_SOURCES}
    PUBLIC_LINK_LIBS mvpose::superquadric opencv_core opencv_imgproc
    PRIVATE_LINK_LIBS nlohmann_json::nlohmann_json TBB::tbb)
endif()
