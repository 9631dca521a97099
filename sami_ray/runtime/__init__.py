"""The Ray layer: actor shells and the driver that wires them. The only package that imports Ray."""
