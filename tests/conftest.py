import pytest


@pytest.fixture(scope="module")
def torch_one_thread():
    """Tiny nets: a second torch thread only adds contention on the 2-core CI machine."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
