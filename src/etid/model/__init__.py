"""The everting-tube model: options, physics (written once), exact and smooth backends."""
