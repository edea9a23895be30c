if(TARGET mvpose_exemplar)
  # These share one tiny tree per binary (about 20 s to build): one ctest
  # test per binary, so that the tree is built once.
  set(MVPOSE_EXEMPLAR_WHOLE_TESTS tree_builder matcher pose_selection likelihood_training)
  foreach(name features chamfer pose_space exemplar_renderer clustering distributions tree_file tree_builder matcher pose_selection likelihood_training)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${name}_test.cc)
      set(whole "")
      if(name IN_LIST MVPOSE_EXEMPLAR_WHOLE_TESTS)
        set(whole WHOLE)
      endif()
      mvpose_add_test(LAYER exemplar NAME ${name} ${whole}
        SOURCES ${name}_test.cc
        LINK_LIBS mvpose::exemplar opencv_imgproc opencv_imgcodecs TBB::tbb)
    endif()
  endforeach()
endif()
