find_package(CLI11 REQUIRED)
set(MVPOSE_CLI_SOURCES main.cc progress.cc common.cc cmd_demo.cc)
set(MVPOSE_CLI_DEFINES "")
# Subcommands whose source exists are compiled in.
foreach(cmd synth dataset eval render tree run motion adapt shape_error experiment)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_${cmd}.cc AND NOT cmd_${cmd}.cc IN_LIST MVPOSE_SKIP_SOURCES)
    list(APPEND MVPOSE_CLI_SOURCES cmd_${cmd}.cc)
    string(TOUPPER ${cmd} CMD)
    list(APPEND MVPOSE_CLI_DEFINES MVPOSE_HAVE_${CMD}_COMMAND)
  endif()
endforeach()
mvpose_add_executable(NAME mvpose_cli OUTPUT_NAME mvpose INSTALL
  SOURCES ${MVPOSE_CLI_SOURCES}
  LINK_LIBS mvpose::mvpose CLI11::CLI11)
target_compile_definitions(mvpose_cli PRIVATE MVPOSE_VERSION="${PROJECT_VERSION}" ${MVPOSE_CLI_DEFINES})
