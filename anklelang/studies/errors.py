"""A study that cannot run as specified (a user mistake: counts, names, bounds)."""


class StudyError(ValueError):
    """Raised with a message naming the study or option at fault; the CLI prints it plainly."""
