# libadapt: the contour, texture and penalty objectives with closed-form
# gradients, stochastic meta-descent and the NLopt baselines, local pose
# optimisation, frame selection, shape adaptation, texture model
# (method/adapt.md).
set(MVPOSE_ADAPT_CANDIDATE_SOURCES
  src/contour_objective.cc
  src/penalties.cc
  src/smd.cc
  src/local_optimizer.cc
  src/anthropometry.cc
  src/shape_objective.cc
  src/shape_adaptation.cc
  src/frame_selection.cc
  src/texture_model.cc
  src/tree_adaptation.cc
)
mvpose_existing_sources(MVPOSE_ADAPT_SOURCES ${MVPOSE_ADAPT_CANDIDATE_SOURCES})
if(MVPOSE_ADAPT_SOURCES)
  mvpose_add_library(NAME adapt
    SOURCES ${MVPOSE_ADAPT_SOURCES}
    PUBLIC_LINK_LIBS mvpose::exemplar mvpose::superquadric opencv_core
    PRIVATE_LINK_LIBS opencv_imgproc ${MVPOSE_NLOPT_TARGET} nlohmann_json::nlohmann_json TBB::tbb)
endif()
