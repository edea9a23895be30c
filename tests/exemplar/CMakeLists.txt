if(TARGET mvpose_exemplar)
  foreach(name features chamfer pose_space exemplar_renderer clustering distributions tree_file tree_builder matcher pose_selection likelihood_training)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${name}_test.cc)
      mvpose_add_test(LAYER exemplar NAME ${name}
        SOURCES ${name}_test.cc
        LINK_LIBS mvpose::exemplar opencv_imgproc opencv_imgcodecs TBB::tbb)
    endif()
  endforeach()
endif()
