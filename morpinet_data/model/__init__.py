"""D-Net: the network, its training (local and Ray), its configuration and the ONNX export."""
