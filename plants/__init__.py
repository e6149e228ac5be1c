"""Plant files shipped with doa: this folder is installed as the package data ``doa.plants``."""
