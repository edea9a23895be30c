# Suites that build a tiny tree or a synthetic scene once per binary: one
# ctest test per binary.
set(MVPOSE_MVPOSE_WHOLE_TESTS cascade papf adaptation texture_cue online_adaptation)
foreach(name atomic_file demo records calibration dataset dataset_import evaluation overlay synth preprocess carving background config cascade pipeline training tracker papf adaptation texture_cue online_adaptation)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${name}_test.cc)
    set(whole "")
    if(name IN_LIST MVPOSE_MVPOSE_WHOLE_TESTS)
      set(whole WHOLE)
    endif()
    mvpose_add_test(LAYER mvpose NAME ${name} ${whole}
      SOURCES ${name}_test.cc
      LINK_LIBS mvpose::mvpose opencv_imgcodecs opencv_imgproc opencv_videoio nlohmann_json::nlohmann_json)
  endif()
endforeach()
