<?xml version="1.0" encoding="utf-8"?>
<!-- Stiff case: a sphere lit from above by a point light (radiance ~1e8 at the top) and from below by a directional light of irradiance 5e-8 (radiance ~1e-8): the image spans 16 decades. -->
<scene version="3.0.0">
    <integrator type="direct"/>
    <sensor type="perspective">
        <float name="fov" value="35"/>
        <float name="near_clip" value="0.01"/>
        <float name="far_clip" value="10000.0"/>
        <transform name="to_world">
            <lookat origin="4, 0, 0" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="diffuse" id="clay"><rgb name="reflectance" value="0.6, 0.6, 0.6"/></bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 0, 0"/>
        <float name="radius" value="1"/>
        <ref id="clay"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="0, 1.5, 0"/>
        <rgb name="intensity" value="25000000.0, 25000000.0, 25000000.0"/>
    </emitter>
    <emitter type="directional" id="faint">
        <vector name="direction" value="0, 1, 0"/>
        <rgb name="irradiance" value="5e-8, 5e-8, 5e-8"/>
    </emitter>
</scene>
