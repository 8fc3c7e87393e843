canopy_test(topics_test SOURCES topics_test.cpp DEPS canopy::topics)
find_package(Threads REQUIRED)
target_link_libraries(topics_test PRIVATE Threads::Threads)
