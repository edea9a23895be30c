if(TARGET mvpose_adapt)
  foreach(name contour_objective penalties smd local_optimizer anthropometry shape_objective shape_adaptation frame_selection texture_model tree_adaptation)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${name}_test.cc)
      mvpose_add_test(LAYER adapt NAME ${name}
        SOURCES ${name}_test.cc
        LINK_LIBS mvpose::adapt opencv_imgproc Ceres::ceres)
    endif()
  endforeach()
endif()
