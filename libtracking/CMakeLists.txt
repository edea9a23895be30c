# libtracking: motion data (BVH, retargeting, procedural motion), inverse
# kinematics, the transition model, List Viterbi decoding and prediction.
set(MVPOSE_TRACKING_CANDIDATE_SOURCES
  src/bvh.cc
  src/retarget.cc
  src/inverse_kinematics.cc
  src/procedural_motion.cc
  src/motion.cc
  src/transition_model.cc
  src/list_viterbi.cc
  src/kalman.cc
  src/prediction.cc
)
mvpose_existing_sources(MVPOSE_TRACKING_SOURCES ${MVPOSE_TRACKING_CANDIDATE_SOURCES})
if(MVPOSE_TRACKING_SOURCES)
  mvpose_add_library(NAME tracking
    SOURCES ${MVPOSE_TRACKING_SOURCES}
    PUBLIC_LINK_LIBS mvpose::superquadric
    PRIVATE_LINK_LIBS Ceres::ceres nlohmann_json::nlohmann_json TBB::tbb)
  # The default motion model (resources/motion.json, made by `mvpose motion
  # train`) is embedded as a string literal generated at configure time.
  set(motion_json ${CMAKE_CURRENT_SOURCE_DIR}/resources/motion.json)
  if(EXISTS ${motion_json} AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/src/transition_model.cc)
    set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${motion_json})
    file(READ ${motion_json} MVPOSE_MOTION_JSON)
    set(generated_dir ${CMAKE_CURRENT_BINARY_DIR}/generated)
    file(CONFIGURE OUTPUT ${generated_dir}/mvpose_default_motion_model.inc
      CONTENT "constexpr const char* kDefaultMotionModelJson = R\"mvpose_json(@MVPOSE_MOTION_JSON@)mvpose_json\";\n"
      @ONLY)
    target_include_directories(mvpose_tracking PRIVATE ${generated_dir})
    target_compile_definitions(mvpose_tracking PRIVATE MVPOSE_HAVE_DEFAULT_MOTION_MODEL)
  endif()
endif()
