"""Exceptions for user mistakes. The CLI prints their message in one line and exits with code 2."""


class QuadoptError(Exception):
    """A user mistake (bad file, unknown name, inconsistent option): reported without a traceback."""


class VehicleError(QuadoptError):
    """A vehicle file is missing, malformed, or physically inconsistent."""


class ProblemError(QuadoptError):
    """A problem file is missing, malformed, or inconsistent."""
