// Loads an SDF file with libsdformat and prints every error; exit status 1 if any.
// Built by tests/reference.py (g++ and pkg-config sdformat) the first time a test needs it.
#include <iostream>
#include <sdf/sdf.hh>

int main(int argc, char **argv) {
  if (argc != 2) {
    std::cerr << "usage: sdf_check FILE.sdf" << std::endl;
    return 2;
  }
  sdf::Root root;
  sdf::Errors errors = root.Load(argv[1]);
  for (const auto &e : errors) std::cout << "error: " << e << std::endl;
  if (!errors.empty()) return 1;
  const sdf::Model *model = root.Model();
  if (model == nullptr) {
    std::cout << "error: no model in file" << std::endl;
    return 1;
  }
  std::cout << "model " << model->Name() << " links " << model->LinkCount() << " joints " << model->JointCount()
            << std::endl;
  return 0;
}
