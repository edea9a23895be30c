# libsuperquadric: geometry layer (mvpose::sq). Depends on Eigen and Embree
# only (plus header-only nlohmann-json inside the BodyShape reader).
set(MVPOSE_SQ_CANDIDATE_SOURCES
  src/superquadric.cc
  src/body.cc
  src/body_json.cc
  src/pose.cc
  src/kinematics.cc
  src/collision.cc
  src/metrics.cc
  src/camera.cc
  src/reference_rig.cc
  src/raycaster.cc
  src/mesh_scene.cc
  src/embree_device.cc
)
mvpose_existing_sources(MVPOSE_SQ_SOURCES ${MVPOSE_SQ_CANDIDATE_SOURCES})

mvpose_add_library(NAME superquadric
  SOURCES ${MVPOSE_SQ_SOURCES}
  PUBLIC_LINK_LIBS Eigen3::Eigen
  PRIVATE_LINK_LIBS embree nlohmann_json::nlohmann_json)
