"""Networks: LaDyNet and the architecture registry."""
