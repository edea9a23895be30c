if(TARGET mvpose_tracking)
  foreach(name bvh retarget inverse_kinematics procedural_motion transition_model list_viterbi kalman prediction)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${name}_test.cc)
      mvpose_add_test(LAYER tracking NAME ${name}
        SOURCES ${name}_test.cc
        LINK_LIBS mvpose::tracking Ceres::ceres nlohmann_json::nlohmann_json)
    endif()
  endforeach()
endif()
