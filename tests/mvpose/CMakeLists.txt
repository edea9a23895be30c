foreach(name atomic_file demo records calibration dataset dataset_import evaluation overlay synth preprocess carving background config cascade pipeline training tracker)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${name}_test.cc)
    mvpose_add_test(LAYER mvpose NAME ${name}
      SOURCES ${name}_test.cc
      LINK_LIBS mvpose::mvpose opencv_imgcodecs opencv_imgproc opencv_videoio nlohmann_json::nlohmann_json)
  endif()
endforeach()
